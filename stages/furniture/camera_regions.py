"""Robot-based camera sampling spaces of a furniture unit (SPEC §3, thesis §5.2.2, Fig. 5.8).

All regions are 2-D polygons in the unit frame (x-y plane, metres):

- footprint: a concave hull (shapely.concave_hull) of the unit's shadow on the floor,
  united with the exact shadow so that no part of the unit sticks out of it;
- camera-origin region: the band at distance [band_min, band_max] from the footprint,
  minus everything within ``wall_clearance`` of a wall and everything behind a wall
  (a wall stands for the room wall: the robot cannot stand on its far side);
- look-to region: the footprint dilated by ``look_to_dilation``.

Both regions are stored as polygons (the true regions) and rasterised on a global grid
of ``cell`` m (cell centres at (i + 1/2)·cell): every cell meeting a region (with a
positive intersection area) is kept. A sample takes a random cell plus a uniform offset
inside it and is rejected (cell and offset drawn again) while it falls outside the true
region, so samples are uniform over the true region and satisfy its distance
constraints, and the band reaches from band_min to band_max. lv uses the true area.

Polygonal buffers: GEOS puts the vertices of a round buffer corner on the circle, so the
chords lie inside it. A band's outer buffer therefore never reaches beyond band_max; the
buffers that are *subtracted* (the inner band edge, the wall clearance) are grown by
1/cos(half the corner segment angle) so that no point of the region is nearer than the
nominal distance.

The sampling helpers take the caller's ``np.random.Generator`` and an annotation
(``schemas.furniture.FurnitureAnnotation``).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import shapely
from shapely.geometry import MultiPoint, Polygon
from shapely.geometry.polygon import orient

from homegrasp.schemas.furniture import FurnitureAnnotation, RegionPart, Workspace, stored_ring
from homegrasp.schemas.tolerances import SLIVER_AREA_M2, SNAP_M
from homegrasp.stages.sampling import sample_triangles

# Far side of a wall is cut with a half-plane approximated by a rectangle this large (m).
HALF_PLANE_M = 100.0
# Segments per quarter circle of every buffer (shapely's default).
QUAD_SEGS = 8
# A rejection sampler gives up after this many draws in a row outside the true region.
MAX_REJECTIONS = 1000


class RegionSamplingError(RuntimeError):
    """A region's cells and its true polygon disagree: no sample inside after MAX_REJECTIONS draws."""


def footprint_hull(vertices: np.ndarray, faces: np.ndarray, ratio: float) -> Polygon:
    """Concave hull of the floor shadow of a mesh.

    vertices: (V, 3) float (m, unit frame); faces: (F, 3) int; ratio: shapely
    concave_hull ratio (0 = most concave, 1 = convex hull). Returns a hole-free polygon.
    """
    tris = np.asarray(vertices)[np.asarray(faces)][:, :, :2]
    polys = shapely.polygons(np.round(tris, 6))
    polys = polys[shapely.area(polys) > SLIVER_AREA_M2]
    shadow = shapely.union_all(polys, grid_size=SNAP_M) if len(polys) else Polygon()
    hull = shapely.concave_hull(MultiPoint(np.unique(np.round(tris.reshape(-1, 2), 6), axis=0)), ratio=ratio)
    merged = shapely.make_valid(shapely.union_all([hull, shadow], grid_size=SNAP_M))
    if merged.geom_type != "Polygon":
        merged = merged.convex_hull  # disjoint pieces: join them
    return orient(Polygon(merged.exterior), sign=1.0)


def wall_footprints(wall_sizes: np.ndarray, T_world_wall: np.ndarray) -> list[Polygon]:
    """(W, 3) wall box sizes and (W, 4, 4) poses -> their floor footprints (rectangles, m)."""
    out = []
    for size, T in zip(np.asarray(wall_sizes), np.asarray(T_world_wall)):
        hx, hy = size[0] / 2, size[1] / 2
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        xy = corners @ T[:2, :2].T + T[:2, 3]
        out.append(Polygon(xy))
    return out


def _behind(wall: Polygon, centre: np.ndarray) -> Polygon:
    """The half-plane beyond a wall rectangle, seen from ``centre`` (2,), as a big rectangle."""
    rect = np.asarray(wall.minimum_rotated_rectangle.exterior.coords)[:4]
    e0, e1 = rect[1] - rect[0], rect[2] - rect[1]
    long_, short = (e0, e1) if np.linalg.norm(e0) >= np.linalg.norm(e1) else (e1, e0)
    u = long_ / np.linalg.norm(long_)
    n = short / np.linalg.norm(short)
    c = rect.mean(axis=0)
    if np.dot(n, centre - c) > 0:
        n = -n
    far = c + n * np.linalg.norm(short) / 2  # the wall's far face
    L = HALF_PLANE_M
    return Polygon([far - L * u, far + L * u, far + L * u + L * n, far - L * u + L * n])


def _exclusion(geom, distance: float):
    """``geom`` grown by at least ``distance`` m everywhere (round corners circumscribe the circle)."""
    return geom.buffer(distance / np.cos(np.pi / (4 * QUAD_SEGS)), quad_segs=QUAD_SEGS)


def camera_origin_region(hull: Polygon, walls: list[Polygon], band_min: float, band_max: float,
                         wall_clearance: float):
    """Band [band_min, band_max] m around ``hull`` minus wall clearance and the far side of walls.

    Every point of the result is at distance in [band_min, band_max] from ``hull`` and at
    least ``wall_clearance`` from every wall (module docstring: polygonal buffers).
    Returns a shapely (Multi)Polygon, possibly empty.
    """
    region = hull.buffer(band_max, quad_segs=QUAD_SEGS).difference(_exclusion(hull, band_min))
    centre = np.array(hull.centroid.coords[0])
    for w in walls:
        region = region.difference(_exclusion(w, wall_clearance)).difference(_behind(w, centre))
    return region


def look_to_region(hull: Polygon, dilation: float) -> Polygon:
    """``hull`` dilated by ``dilation`` m (its true area enters lv)."""
    return hull.buffer(dilation, quad_segs=QUAD_SEGS)


def rasterise(region, cell: float) -> np.ndarray:
    """Centres (n, 2) of the grid cells (edge ``cell`` m) meeting ``region`` with a positive area.

    The grid is global (centres at (i + 1/2)·cell), so rasters of different units align;
    rows are ordered by (y, x). The cells cover the region: a random cell plus a uniform
    offset, rejected outside the region, is uniform over it (``sample_in_region``).
    """
    if region.is_empty:
        return np.zeros((0, 2))
    xmin, ymin, xmax, ymax = region.bounds
    i = np.arange(np.floor(xmin / cell), np.ceil(xmax / cell))
    j = np.arange(np.floor(ymin / cell), np.ceil(ymax / cell))
    gi, gj = np.meshgrid(i, j, indexing="xy")
    centres = np.column_stack([(gi.ravel() + 0.5) * cell, (gj.ravel() + 0.5) * cell])
    boxes = shapely.box(centres[:, 0] - cell / 2, centres[:, 1] - cell / 2,
                        centres[:, 0] + cell / 2, centres[:, 1] + cell / 2)
    shapely.prepare(region)
    meets = shapely.intersects(region, boxes)
    meets[meets] = shapely.area(shapely.intersection(region, boxes[meets])) > 0.0
    return np.round(centres[meets], 6)


def region_parts(region, decimals: int = 6) -> tuple[RegionPart, ...]:
    """A shapely (Multi)Polygon -> its polygons as records (rings rounded to ``decimals``, not closed)."""
    parts = [g for g in shapely.get_parts(region) if g.geom_type == "Polygon" and not g.is_empty]
    return tuple(RegionPart(exterior=stored_ring(orient(g, sign=1.0).exterior.coords, decimals),
                            holes=tuple(stored_ring(h.coords, decimals) for h in orient(g, sign=1.0).interiors))
                 for g in parts)


def region_geometry(parts: tuple[RegionPart, ...]):
    """Records -> a shapely MultiPolygon (the stored true region)."""
    return shapely.MultiPolygon([Polygon(p.exterior, holes=[list(h) for h in p.holes]) for p in parts])


def region_area(parts: tuple[RegionPart, ...]) -> float:
    """True area (m²) of a stored region."""
    return float(sum(Polygon(p.exterior, holes=[list(h) for h in p.holes]).area for p in parts))


# ---------------------------------------------------------------- sampling helpers


def workspace_polygon(ws: Workspace) -> Polygon:
    return Polygon(ws.polygon, holes=[list(h) for h in ws.holes])


def sample_in_polygon(polygon: Polygon, rng: np.random.Generator) -> np.ndarray:
    """A uniform point (2,) inside ``polygon`` (constrained Delaunay triangles, area-weighted)."""
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(polygon))
    coords = np.array([np.asarray(t.exterior.coords)[:3] for t in tris])  # (T, 3, 2)
    points, _ = sample_triangles(coords, shapely.area(tris), 1, rng)
    return points[0]


def sample_workspace_position(ann: FurnitureAnnotation, rng: np.random.Generator) -> tuple[int, np.ndarray]:
    """Draw a workspace with probability proportional to its area and a uniform point on it.

    Returns (workspace index, (3,) float64 xyz in the unit frame, z = workspace height).
    """
    areas = np.array([w.area for w in ann.workspaces])
    index = int(rng.choice(len(areas), p=areas / areas.sum()))
    ws = ann.workspaces[index]
    xy = sample_in_polygon(workspace_polygon(ws), rng)
    return index, np.array([xy[0], xy[1], ws.height])


@lru_cache(maxsize=64)
def _prepared_region(parts: tuple[RegionPart, ...]):
    geom = region_geometry(parts)
    shapely.prepare(geom)
    return geom


def sample_in_region(cells: tuple, cell: float, parts: tuple[RegionPart, ...], rng: np.random.Generator) -> np.ndarray:
    """A uniform point (2,) of the true region ``parts`` (m): a random cell of ``cells``
    (centres, edge ``cell``) plus a uniform offset in it, both drawn again while the point
    lies outside the region. Raises RegionSamplingError after MAX_REJECTIONS draws."""
    centres = np.asarray(cells, dtype=np.float64)
    region = _prepared_region(tuple(parts))
    for _ in range(MAX_REJECTIONS):
        k = int(rng.integers(len(centres)))
        xy = centres[k] + rng.uniform(-cell / 2, cell / 2, size=2)
        if shapely.contains_xy(region, xy[0], xy[1]):
            return xy
    raise RegionSamplingError(f"no point inside the region after {MAX_REJECTIONS} draws from {len(centres)} cells")


def _sample_xy(ann: FurnitureAnnotation, cells: tuple, parts: tuple[RegionPart, ...], rng: np.random.Generator
               ) -> np.ndarray:
    if parts:
        return sample_in_region(cells, ann.cell_size, parts, rng)
    if ann.version >= 2:
        raise RegionSamplingError(f"annotation {ann.id} (version {ann.version}) stores no region polygon")
    # A version-1 annotation (an older dataset) kept only cells lying fully inside its region.
    centres = np.asarray(cells, dtype=np.float64)
    return centres[int(rng.integers(len(centres)))] + rng.uniform(-ann.cell_size / 2, ann.cell_size / 2, size=2)


def sample_camera_origin(ann: FurnitureAnnotation, rng: np.random.Generator) -> np.ndarray:
    """(3,) camera origin (m, unit frame): uniform in the true camera-origin region, z ~ U(height range)."""
    xy = _sample_xy(ann, ann.camera_cells, ann.camera_region, rng)
    return np.array([xy[0], xy[1], rng.uniform(*ann.camera_height_range)])


def sample_look_to(ann: FurnitureAnnotation, rng: np.random.Generator) -> np.ndarray:
    """(3,) look-to point (m, unit frame): uniform in the true look-to region, z ~ U(look-to range)."""
    xy = _sample_xy(ann, ann.look_to_cells, ann.look_to_region, rng)
    return np.array([xy[0], xy[1], rng.uniform(*ann.look_to_height_range)])


def workspace_contains(ann: FurnitureAnnotation, index: int, points_xy: np.ndarray) -> np.ndarray:
    """(n, 2) x-y points (m, unit frame) -> (n,) bool: inside (or on the edge of) workspace ``index``.

    The drop uses it on an object's projected hull points: any False means the object
    left its workspace or overhangs its edge.
    """
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    poly = workspace_polygon(ann.workspaces[index])
    return shapely.intersects_xy(poly, pts[:, 0], pts[:, 1])
