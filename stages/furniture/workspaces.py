"""Object workspaces from a furniture mesh alone (SPEC §3, thesis §5.2.2).

A workspace is a connected region of horizontal, upward-facing faces that can
hold an object. Regions are found geometrically: faces whose normal is within
``normal_tolerance_rad`` of +z, grouped by height into levels, unioned (shapely)
into connected polygons, then filtered:

- too small: area below ``min_area``;
- too narrow: nothing is left after eroding by ``min_width / 2`` (rims, the top
  edges of panels and boards);
- no headroom: upward rays from a grid over the region must travel at least
  ``min_headroom`` before hitting the mesh on at least ``min_headroom_fraction``
  of the grid (the open top of a covered shelf passes, a face hidden under a
  board does not). Undersides never qualify: their normals point down.

The thesis stored each region's convex hull; we store the region polygon itself
(holes included, e.g. around a table's column), which is exact for box furniture
and never lets a sample fall outside the real surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from homegrasp.schemas.tolerances import DEGENERATE_AREA_M2, SNAP_M

# Coordinates are snapped to this grid (m) before the union so that faces sharing
# an edge up to floating-point noise merge into one region.
# Rays start this far above the face (m); larger than the height error of a face
# tilted by the normal tolerance over a few centimetres, tiny against any headroom.
RAY_START_M = 0.002


@dataclass(frozen=True)
class Region:
    """A horizontal region: polygon (unit frame, m), height z (m), area (m²), and why it was dropped."""

    polygon: Polygon
    height: float
    area: float
    reason: str = ""


def upward_faces(normals: np.ndarray, tolerance_rad: float) -> np.ndarray:
    """(F, 3) unit face normals -> (F,) bool, True where the normal is within tolerance of +z."""
    return np.asarray(normals)[:, 2] >= np.cos(tolerance_rad)


def level_labels(heights: np.ndarray, tol: float) -> np.ndarray:
    """(n,) face heights (m) -> (n,) int level labels; sorted heights split at gaps > tol."""
    order = np.argsort(heights, kind="stable")
    gaps = np.diff(heights[order]) > tol
    labels_sorted = np.concatenate([[0], np.cumsum(gaps)])
    labels = np.empty(len(heights), dtype=np.int64)
    labels[order] = labels_sorted
    return labels


def headroom(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(n, 3) points (m, unit frame) -> (n,) free distance straight up to the mesh (inf if none).

    A point inside a solid (its first hit is a face seen from behind, i.e. the ray
    leaves the solid) has headroom 0: that is a face hidden under another part.
    """
    if len(points) == 0:
        return np.zeros(0)
    origins = np.asarray(points, dtype=np.float64)
    dirs = np.tile([0.0, 0.0, 1.0], (len(origins), 1))
    locations, index_ray, index_tri = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    free = np.full(len(origins), np.inf)
    if len(index_ray):
        dist = locations[:, 2] - origins[index_ray, 2]
        leaving = mesh.face_normals[index_tri, 2] > 0.0
        free[index_ray] = np.where(leaving, 0.0, dist)
    return free


def grid_points(polygon: Polygon, spacing: float) -> np.ndarray:
    """(n, 2) points of a square grid (spacing m) inside polygon; its representative point if none."""
    xmin, ymin, xmax, ymax = polygon.bounds
    xs = np.arange(xmin + spacing / 2, xmax, spacing)
    ys = np.arange(ymin + spacing / 2, ymax, spacing)
    if len(xs) and len(ys):
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        pts = pts[shapely.contains_xy(polygon, pts[:, 0], pts[:, 1])]
        if len(pts):
            return pts
    p = polygon.representative_point()
    return np.array([[p.x, p.y]])


def _parts(geom) -> list[Polygon]:
    if isinstance(geom, Polygon):
        return [geom] if not geom.is_empty else []
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]


def horizontal_regions(vertices: np.ndarray, faces: np.ndarray, tolerance_rad: float,
                       height_tol: float) -> list[Region]:
    """All connected upward regions of a mesh, before filtering.

    vertices: (V, 3) float (m, unit frame); faces: (F, 3) int. Returns regions sorted
    by (height, x, y) of their representative point, so the order is deterministic.
    """
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    up = upward_faces(mesh.face_normals, tolerance_rad) & (mesh.area_faces > DEGENERATE_AREA_M2)
    if not up.any():
        return []
    tris = mesh.triangles[up]
    heights = tris[:, :, 2].mean(axis=1)
    labels = level_labels(heights, height_tol)
    out: list[Region] = []
    for lab in np.unique(labels):
        sel = labels == lab
        polys = shapely.polygons(np.round(tris[sel][:, :, :2] / SNAP_M) * SNAP_M)
        polys = polys[shapely.area(polys) > 0]
        if len(polys) == 0:
            continue
        merged = shapely.make_valid(shapely.union_all(polys, grid_size=SNAP_M))
        # Area-weighted height of the level (faces of a level differ by < height_tol).
        w = shapely.area(shapely.polygons(tris[sel][:, :, :2]))
        h = float(np.average(heights[sel], weights=w)) if w.sum() > 0 else float(heights[sel].mean())
        for part in _parts(merged):
            part = orient(part.simplify(SNAP_M * 10), sign=1.0)
            if part.area > 0:
                out.append(Region(part, h, float(part.area)))
    out.sort(key=lambda r: (round(r.height, 6), round(r.polygon.representative_point().x, 6),
                            round(r.polygon.representative_point().y, 6)))
    return out


def extract_workspaces(vertices: np.ndarray, faces: np.ndarray, *, normal_tolerance_rad: float,
                       min_area: float, min_width: float, min_headroom: float, ray_spacing: float,
                       min_headroom_fraction: float, height_tol: float) -> tuple[list[Region], list[Region]]:
    """Workspaces of a furniture mesh.

    vertices: (V, 3) float64, metres, unit frame (z up, floor z = 0); faces: (F, 3) int.
    Returns (kept, dropped): kept regions that can hold objects and the dropped ones,
    each dropped region with its reason ('area', 'narrow', 'headroom').
    """
    regions = horizontal_regions(vertices, faces, normal_tolerance_rad, height_tol)
    if not regions:
        return [], []
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    kept: list[Region] = []
    dropped: list[Region] = []
    for r in regions:
        if r.area < min_area:
            dropped.append(Region(r.polygon, r.height, r.area, "area"))
            continue
        if r.polygon.buffer(-min_width / 2).is_empty:
            dropped.append(Region(r.polygon, r.height, r.area, "narrow"))
            continue
        pts = grid_points(r.polygon, ray_spacing)
        origins = np.column_stack([pts, np.full(len(pts), r.height + RAY_START_M)])
        free = headroom(mesh, origins) + RAY_START_M
        if np.mean(free >= min_headroom) < min_headroom_fraction:
            dropped.append(Region(r.polygon, r.height, r.area, "headroom"))
            continue
        kept.append(r)
    return kept, dropped
