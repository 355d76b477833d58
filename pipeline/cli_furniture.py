"""``homegrasp furniture ...``: previews (thesis Fig. 5.8), set statistics (Fig. 5.6, 5.7, 5.9)
and the ingestion report of a dataset root (``furniture report ROOT``).

Both commands read the committed ``furniture_annotations/`` by default, or a dataset
root's ``furniture.annotate/`` units with ``--root``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import typer  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from homegrasp.pipeline.io.furniture import read_annotation, read_annotations  # noqa: E402
from homegrasp.pipeline.io.report import FURNITURE_COLUMNS, furniture_report, show_report, write_report
from homegrasp.registry import REGISTRY  # noqa: E402
from homegrasp.schemas.furniture import FurnitureAnnotation  # noqa: E402

app = typer.Typer(help="Furniture annotations: previews and statistics.")
DEFAULT_DIR = Path(__file__).resolve().parents[1] / "furniture_annotations"
STATS_DRAWS = 200


def _source_dir(root: Path | None) -> Path:
    return DEFAULT_DIR if root is None else Path(root) / "furniture.annotate"


def _load(uid: str, root: Path | None) -> FurnitureAnnotation:
    d = _source_dir(root)
    path = d / f"{uid}.json" if (d / f"{uid}.json").is_file() else d / uid / "annotation.json"
    if not path.is_file():
        raise typer.BadParameter(f"no annotation for {uid!r} in {d}")
    return read_annotation(path)


def _cells(ax, cells, size, color, label):
    for i, (x, y) in enumerate(cells):
        ax.add_patch(Rectangle((x - size / 2, y - size / 2), size, size, color=color, alpha=0.35, lw=0,
                               label=label if i == 0 else None))


def draw_preview(ann: FurnitureAnnotation, out: Path) -> None:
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


@app.command()
def preview(uid: Annotated[str, typer.Argument(help="Unit id, e.g. shelf-003.")],
            output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")],
            root: Annotated[Path | None, typer.Option(help="Dataset root (default: committed annotations).")] = None) -> None:
    """Top-down view (footprint, workspaces with heights, camera and look-to regions, walls) plus a side view."""
    draw_preview(_load(uid, root), output)
    typer.echo(f"wrote {output}")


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


@app.command()
def stats(output: Annotated[Path, typer.Option("-o", "--output", help="Directory for plots and tables.")],
          root: Annotated[Path | None, typer.Option(help="Dataset root (default: committed annotations).")] = None) -> None:
    """Workspace area, workspace count, look-to volume (Fig. 5.6) and object/image densities (Fig. 5.7, 5.9)."""
    anns = read_annotations(_source_dir(root))
    if not anns:
        raise typer.BadParameter(f"no annotations in {_source_dir(root)}")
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
    typer.echo("\n".join(summary[1:]))
    typer.echo(f"wrote {output}")


@app.command()
def report(root: Annotated[Path, typer.Argument(help="Dataset root.")],
           output: Annotated[Path | None, typer.Option("-o", "--output", help="Also write the rows (.csv or .json).")] = None,
           width: Annotated[int, typer.Option(help="Cut table cells to this many characters.")] = 60) -> None:
    """Every furniture unit of the root: prepared / rejected (why), units applied, extents, workspaces and heights."""
    typer.echo(show_report(furniture_report(root, REGISTRY), FURNITURE_COLUMNS, width, output))


if __name__ == "__main__":
    app()
