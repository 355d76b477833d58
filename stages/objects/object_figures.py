"""Object previews and set statistics (``homegrasp objects preview | stats``): a prepared object's
visual mesh with a few sampled grasps drawn as grippers beside its convex hulls (object frame,
``PREVIEW_SIZE_PX``), and the shape complexity × grasp difficulty figure of the thesis' Fig. 5.4.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from homegrasp.pipeline.io.meshes import read_obj
from homegrasp.pipeline.io.objects import read_grasps, read_hulls, read_object
from homegrasp.schemas.gripper import GripperSpec, RobotGripperSpec
from homegrasp.schemas.tolerances import FACET_EDGE_ANGLE_RAD
from homegrasp.stages.sim.gripper_model import GripperModel, load_gripper

PREVIEW_SIZE_PX = (1400, 700)
_DPI = 100
MAX_DRAWN_FACES = 6000


def _box_edges(size, center, T: np.ndarray) -> np.ndarray:
    """(12, 2, 3) edges of a box (full extents ``size``, centre ``center`` in frame A) mapped by T_B_A (4, 4)."""
    s = np.asarray(size, dtype=np.float64) / 2
    c = np.asarray(center, dtype=np.float64)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * s + c
    idx = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)]
    p = corners @ T[:3, :3].T + T[:3, 3]
    return np.array([[p[a], p[b]] for a, b in idx])


def gripper_segments(gripper: GripperSpec | GripperModel, T_obj_tcp: np.ndarray, width: float) -> np.ndarray:
    """(s, 2, 3) line segments (object frame, m) of ``gripper`` closed to ``width`` on the grasp
    whose TCP pose is ``T_obj_tcp`` (4, 4): a box preset's palm and pads (36 edges), a hand
    from its description as the edges of its convex pieces (the real fingers, a linkage
    curled to that width: ``GripperModel.pieces(width)`` in the TCP frame at that width)."""
    spec = gripper if isinstance(gripper, GripperSpec) else gripper.spec
    if spec is not None:
        return np.concatenate([_box_edges(b.size, b.center, T_obj_tcp) for b in spec.boxes(min(width, spec.max_opening_m))])
    assert isinstance(gripper, GripperModel)
    w = min(max(width, gripper.min_opening_m), gripper.max_opening_m)
    out = []
    for piece in gripper.pieces(w):
        hull = trimesh.convex.convex_hull(piece)
        edges = hull.face_adjacency_edges[hull.face_adjacency_angles > FACET_EDGE_ANGLE_RAD]  # no facet diagonals
        p = np.asarray(hull.vertices) @ T_obj_tcp[:3, :3].T + T_obj_tcp[:3, 3]
        out.append(p[edges])
    return np.concatenate(out)


def pick_grasps(eps_fc: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` grasps spread over the quality ranking (best first), deterministic."""
    order = np.argsort(-np.asarray(eps_fc), kind="stable")
    if len(order) <= n:
        return order
    return order[np.unique(np.linspace(0, len(order) - 1, n).round().astype(int))]


def draw_object_preview(unit_dir: Path, grasp_dir: Path | None, gripper: GripperSpec | RobotGripperSpec | GripperModel,
                        out: Path, n_grasps: int = 6) -> dict:
    """Render the prepared object in ``unit_dir`` (visual mesh + grippers | hulls) to ``out`` (PNG,
    ``PREVIEW_SIZE_PX``). Returns what was drawn: {faces, hulls, grasps}."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    hand = gripper if isinstance(gripper, GripperModel) else load_gripper(gripper)
    rec = read_object(unit_dir)
    v, f = read_obj(Path(unit_dir) / rec.files.visual)
    step = max(1, int(np.ceil(len(f) / MAX_DRAWN_FACES)))
    hulls = read_hulls(Path(unit_dir) / rec.files.hulls)
    segs = np.zeros((0, 2, 3))
    chosen = np.zeros(0, dtype=int)
    if grasp_dir is not None and (Path(grasp_dir) / "grasps").exists():
        table = read_grasps(grasp_dir)
        chosen = pick_grasps(table.eps_fc, n_grasps)
        if len(chosen):
            segs = np.concatenate([gripper_segments(hand, table.T_obj_tcp[i], float(table.width[i])) for i in chosen])
    fig = Figure(figsize=(PREVIEW_SIZE_PX[0] / _DPI, PREVIEW_SIZE_PX[1] / _DPI), dpi=_DPI)
    lim_pts = np.vstack([v, segs.reshape(-1, 3)]) if len(segs) else v
    centre = (lim_pts.min(0) + lim_pts.max(0)) / 2
    half = float(np.ptp(lim_pts, axis=0).max()) / 2
    cmap = matplotlib.colormaps["tab20"]
    for i, title in enumerate((f"{rec.id}: visual mesh + {len(chosen)} grasps", f"{rec.n_hulls} convex hulls ({rec.decomposition})"
                                 + (f"\n{rec.hull_deviation.summary()}" if rec.hull_deviation else ""))):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        if i == 0:
            ax.add_collection3d(Poly3DCollection(v[f[::step]], facecolor="steelblue", edgecolor="none", alpha=0.85))
            if len(segs):
                ax.add_collection3d(Line3DCollection(segs, colors="crimson", linewidths=0.7))
        else:
            for k, h in enumerate(hulls):
                hm = trimesh.convex.convex_hull(h)
                ax.add_collection3d(Poly3DCollection(hm.vertices[hm.faces], facecolor=cmap(k % 20), edgecolor="k",
                                                     linewidths=0.2, alpha=0.7))
        for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            setlim(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(title, fontsize=9)
    extents = " x ".join(f"{1000 * e:.0f}" for e in rec.extents_m)
    fig.suptitle(f"{rec.name} ({rec.set}), {extents} mm, {rec.mass_kg:.3f} kg, object frame (origin = COM)", fontsize=10)
    fig.savefig(out, format="png", dpi=_DPI, metadata={"Software": None})
    return {"faces": int(len(f[::step])), "hulls": len(hulls), "grasps": int(len(chosen))}


def complexity_table(cands: list, selected_only: bool) -> str:
    """Markdown rows per complexity value: objects, median and range of difficulty."""
    lines = ["| complexity | objects | difficulty median | difficulty min-max |", "|---|---|---|---|"]
    for v in range(8):
        d = [c.difficulty for c in cands if c.complexity == v and (c.selected or not selected_only)]
        n = len(d)
        d = [x for x in d if x is not None]
        med = f"{np.median(d):.1f}" if d else "-"
        rng = f"{min(d):.1f}-{max(d):.1f}" if d else "-"
        lines.append(f"| {v} | {n} | {med} | {rng} |")
    return "\n".join(lines)


def complexity_difficulty_png(cands: list, selected_only: bool, out: Path) -> None:
    """Thesis Fig. 5.4: a) shape complexity per category (stacked), b) grasp difficulty
    (larger = harder), c) complexity × difficulty scatter (selected objects filled)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    shown = [c for c in cands if c.selected or not selected_only]
    cats = sorted({c.category for c in shown})
    cmap = matplotlib.colormaps["tab20"]
    fig = Figure(figsize=(15, 4.5), dpi=_DPI)
    ax = fig.add_subplot(1, 3, 1)
    bottom = np.zeros(8)
    for i, cat in enumerate(cats):
        h = np.bincount([c.complexity for c in shown if c.category == cat], minlength=8)[:8]
        ax.bar(np.arange(8), h, bottom=bottom, color=cmap(i % 20), label=cat)
        bottom += h
    ax.set_xlabel("shape complexity")
    ax.set_ylabel("objects")
    ax.set_title(f"a) shape complexity ({len(shown)} objects)")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 2)
    d = [c.difficulty for c in shown if c.difficulty is not None]
    ax.hist(d, bins=[float(b) for b in np.linspace(0, 100, 21)], color="#9ecae1")
    ax.set_xlabel("grasp difficulty (100 - EGAD: larger = harder)")
    ax.set_ylabel("objects")
    ax.set_title(f"b) grasp difficulty ({len(d)} with grasps)")
    ax = fig.add_subplot(1, 3, 3)
    jitter = np.linspace(-0.25, 0.25, 7)
    for i, cat in enumerate(cats):
        pts = [(c.complexity + jitter[k % 7], c.difficulty, c.selected) for k, c in enumerate(shown)
               if c.category == cat and c.difficulty is not None]
        if pts:
            x, y, sel = (np.array(v) for v in zip(*pts))
            ax.scatter(x[sel], y[sel], color=cmap(i % 20), s=14)
            ax.scatter(x[~sel], y[~sel], facecolors="none", edgecolors=cmap(i % 20), s=14)
    ax.set_xlabel("shape complexity")
    ax.set_ylabel("grasp difficulty")
    ax.set_xlim(-0.5, 7.5)
    ax.set_ylim(0, 100)
    marked = any(c.selected for c in shown) and not selected_only
    ax.set_title("c) complexity × difficulty" + (" (filled: selected)" if marked else ""))
    fig.tight_layout()
    fig.savefig(out, format="png", dpi=_DPI, metadata={"Software": None})
