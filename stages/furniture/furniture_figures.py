"""Furniture set previews and statistics (``homegrasp furniture preview | stats``): the thesis'
Fig. 5.8 (top and side view of one unit), Fig. 5.6 (workspace area, count, look-to volume) and
the object / image densities of Fig. 5.7 and 5.9, from the committed ``furniture_annotations/``
(``committed_annotations_dir``) or a dataset root's ``furniture.annotate`` units.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import numpy as np

from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.io.report import write_report
from homegrasp.schemas.furniture import FurnitureAnnotation

STATS_DRAWS = 200
STAGE = "furniture.annotate"


def committed_annotations_dir() -> Path:
    """The annotations shipped with the package (``homegrasp.furniture_annotations``)."""
    return Path(str(files("homegrasp.furniture_annotations")))


def annotation_dir(root: Path | None) -> Path:
    """Where the annotations are read: the committed ones, or ``root``'s ``furniture.annotate`` units."""
    return committed_annotations_dir() if root is None else Path(root) / STAGE


def load_annotation(uid: str, root: Path | None = None) -> FurnitureAnnotation:
    """The annotation of unit ``uid`` (``<uid>.json`` or ``<uid>/annotation.json`` in ``annotation_dir(root)``)."""
    d = annotation_dir(root)
    path = d / f"{uid}.json" if (d / f"{uid}.json").is_file() else d / uid / "annotation.json"
    if not path.is_file():
        raise FileNotFoundError(f"no annotation for {uid!r} in {d}")
    return read_annotation(path)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _cells(ax, cells, size, color, label):
    from matplotlib.patches import Rectangle

    for i, (x, y) in enumerate(cells):
        ax.add_patch(Rectangle((x - size / 2, y - size / 2), size, size, color=color, alpha=0.35, lw=0,
                               label=label if i == 0 else None))


def draw_preview(ann: FurnitureAnnotation, out: Path) -> None:
    """Write the PNG preview of ``ann`` (thesis Fig. 5.8) to ``out``: a top view (footprint, walls,
    workspaces with their heights, camera-origin and look-to cells) and a side view (m, furniture frame)."""
    plt = _pyplot()
    from matplotlib.patches import Polygon as MplPolygon
    from matplotlib.patches import Rectangle

    fig, (top, side) = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.3, 1]})
    _cells(top, ann.camera_cells, ann.cell_size, "tab:blue", "camera-origin region")
    _cells(top, ann.look_to_cells, ann.cell_size, "tab:orange", "look-to region")
    top.add_patch(MplPolygon(ann.footprint, closed=True, fill=False, ec="k", lw=1.5, label="footprint"))
    for i, w in enumerate(ann.walls):
        (sx, sy, _), (px, py, _) = w.size, w.position
        top.add_patch(Rectangle((px - sx / 2, py - sy / 2), sx, sy, color="dimgray", label="wall" if i == 0 else None))
    for i, ws in enumerate(ann.workspaces):
        top.add_patch(MplPolygon(ws.polygon, closed=True, alpha=0.5, fc="tab:green", ec="darkgreen",
                                 label="workspace" if i == 0 else None))
        c = np.mean(np.asarray(ws.polygon), axis=0)
        top.text(c[0], c[1] + 0.03 * (i % 3), f"{ws.height:.2f} m", fontsize=7, ha="center")
    top.set_aspect("equal")
    top.autoscale_view()
    top.set_title(f"{ann.id} ({ann.category}, {ann.split}) top view")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.legend(loc="upper right", fontsize=7)
    # Side view (looking along +y): boxes or the footprint extent, workspaces as lines.
    for b in ann.collision_boxes:
        (sx, _, sz), (px, _, pz) = b.size, b.position
        side.add_patch(Rectangle((px - sx / 2, pz - sz / 2), sx, sz, fc="burlywood", ec="saddlebrown", lw=0.5))
    if not ann.collision_boxes:
        xs = np.asarray(ann.footprint)[:, 0]
        side.add_patch(Rectangle((xs.min(), 0), xs.max() - xs.min(), ann.height, fc="burlywood", alpha=0.5))
    for ws in ann.workspaces:
        xs = np.asarray(ws.polygon)[:, 0]
        side.plot([xs.min(), xs.max()], [ws.height, ws.height], color="darkgreen", lw=2)
    side.axhspan(*ann.camera_height_range, color="tab:blue", alpha=0.15, label="camera heights")
    side.axhspan(*ann.look_to_height_range, color="tab:orange", alpha=0.15, label="look-to heights")
    side.axhline(0.0, color="k", lw=1)
    side.set_aspect("equal")
    side.autoscale_view()
    side.set_title("side view")
    side.set_xlabel("x (m)")
    side.set_ylabel("z (m)")
    side.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def unit_statistics(anns: list[FurnitureAnnotation], seed: int = 0) -> list[dict]:
    """Per unit: wa, workspace count, lv and the median object/image densities of 200 Poisson draws.

    n_o ~ Poisson(lambda_o) clipped to [1, 100] (eq. 5.1), n_i ~ Poisson(lambda_i), at least 10 (eq. 5.2).
    """
    rng = np.random.Generator(np.random.PCG64(seed))
    rows = []
    for a in anns:
        n_o = np.clip(rng.poisson(a.lambda_o, STATS_DRAWS), 1, 100)
        n_i = np.maximum(rng.poisson(a.lambda_i, STATS_DRAWS), 10)
        rows.append({"id": a.id, "category": a.category, "split": a.split, "n_workspaces": len(a.workspaces),
                     "wa_m2": round(a.wa, 4), "lv_m3": round(a.lv, 4),
                     "min_height_m": round(min(w.height for w in a.workspaces), 4),
                     "max_height_m": round(max(w.height for w in a.workspaces), 4),
                     "objects_per_m2": round(float(np.median(n_o / a.wa)), 3),
                     "images_per_m3": round(float(np.median(n_i / a.lv)), 3),
                     "_obj": n_o / a.wa, "_img": n_i / a.lv})
    return rows


def write_set_statistics(anns: list[FurnitureAnnotation], output: Path) -> list[str]:
    """Write ``furniture_stats.csv`` / ``.md`` and the figures 5.6, 5.7 and 5.9 of ``anns`` into
    ``output``; returns the per-category summary rows (Markdown)."""
    plt = _pyplot()
    output.mkdir(parents=True, exist_ok=True)
    rows = unit_statistics(anns)
    cols = [k for k in rows[0] if not k.startswith("_")]
    write_report([{c: r[c] for c in cols} for r in rows], output / "furniture_stats.csv")
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(str(r[c]) for c in cols) + " |" for r in rows]
    summary = ["", "| category | units | workspace heights min / mean / max (m) | workspaces median (min-max) | lv min / max (m³) |",
               "|---|---|---|---|---|"]
    for cat in ("table", "shelf"):
        sel = [a for a in anns if a.category == cat]
        if not sel:
            continue
        hs = np.array([w.height for a in sel for w in a.workspaces])
        nws = [len(a.workspaces) for a in sel]
        lv = [a.lv for a in sel]
        summary.append(f"| {cat} | {len(sel)} | {hs.min():.3f} / {hs.mean():.3f} / {hs.max():.3f} | "
                       f"{np.median(nws):g} ({min(nws)}-{max(nws)}) | {min(lv):.3f} / {max(lv):.3f} |")
    (output / "furniture_stats.md").write_text("\n".join(lines + summary) + "\n")

    order = np.argsort([r["wa_m2"] for r in rows])
    colors = ["tab:blue" if rows[i]["category"] == "table" else "tab:orange" for i in order]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, key, title in zip(axes, ("wa_m2", "n_workspaces", "lv_m3"),
                              ("a) workspace area wa(f) (m²)", "b) number of workspaces", "c) look-to volume lv(f) (m³)")):
        ax.bar(range(len(rows)), [rows[i][key] for i in order], color=colors)
        ax.set_title(title)
        ax.set_xlabel("furniture unit (sorted by wa)")
    fig.tight_layout()
    fig.savefig(output / "fig5_6_furniture.png", dpi=100)
    plt.close(fig)
    for key, name, ylabel in (("_obj", "fig5_7_object_density.png", "objects / m²"),
                              ("_img", "fig5_9_image_density.png", "images / m³")):
        fig, ax = plt.subplots(figsize=(14, 4))
        ax.boxplot([rows[i][key] for i in order], showfliers=False)
        med = np.median(np.concatenate([r[key] for r in rows]))
        ax.axhline(med, color="r", lw=1, label=f"median {med:.1f}")
        ax.set_ylabel(ylabel)
        ax.set_xticks([])
        ax.legend()
        fig.tight_layout()
        fig.savefig(output / name, dpi=100)
        plt.close(fig)
    return summary[1:]
