"""``homegrasp inspect | stats | export``: look at, summarise and export a dataset root.

``register(app)`` adds the three commands to the main typer app. Each command is a
thin layer over a library function here (``render_inspection``, ``compute_stats`` /
``write_stats``, ``export_dataset``), which the tests call directly as well.
Figures are rendered with matplotlib's Agg backend at fixed sizes (no tight bounding
box), so their pixel size is known: ``INSPECT_SIZE_PX``, ``STATS_SIZE_PX``.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from homegrasp.pipeline.cli_args import ROOT_HELP, root_arg
from homegrasp.pipeline.io.export_gpnetplus import export_split
from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.io.shards import (
    open_shard,
    read_all_grasps,
    read_grasp_offsets,
    read_grasps_of_image,
    read_image,
    read_scene_objects,
    read_shard_attrs,
)
from homegrasp.pipeline.store import open_store as Store
from homegrasp.schemas.balance import bin_edges
from homegrasp.schemas.conventions import camera_inclination, deproject, project, quat_to_matrix
from homegrasp.schemas.outcomes import OUTCOME_NAMES, SEG_FIRST_OBJECT
from homegrasp.training.colormap import depth_to_jet

SCENES_STAGE = "scenes.simulate"
FURNITURE_STAGE = "furniture.annotate"
INSPECT_SIZE_PX = (1500, 450)   # (width, height)
STATS_SIZE_PX = (800, 500)
_DPI = 100


# ---------------------------------------------------------------- shared helpers

def _figure(size_px: tuple[int, int]):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(size_px[0] / _DPI, size_px[1] / _DPI), dpi=_DPI)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, metadata={"Software": None})
    return buf.getvalue()


def committed_shards(root: str | Path) -> dict[str, list[str]]:
    """Committed scenes.simulate unit keys by split (from the shards' scene records), sorted."""
    store = Store(root)
    out: dict[str, list[str]] = {}
    for key in store.committed_keys(SCENES_STAGE):
        attrs = read_shard_attrs(open_shard(store.unit_url(SCENES_STAGE, key)))
        for split in sorted({s.split for s in attrs.scenes}):
            out.setdefault(split, []).append(key)
    return out


def approach_segments(K: np.ndarray, uv: np.ndarray, contact_depth: np.ndarray, quat_cam: np.ndarray,
                      length_m: float = 0.03) -> np.ndarray:
    """Image segments from each visible contact back along its approach direction.

    K (3, 3); uv (N, 2) contact pixels; contact_depth (N,) camera-frame z (m); quat_cam
    (N, 4) wxyz R_cam_grasp. The gripper arrives along +z of the grasp frame, so the
    segment runs from the contact to contact - length_m * z_grasp (where the fingers come
    from). Returns (N, 2, 2) float pixel (u, v) start/end; NaN where the end is behind the camera.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(contact_depth, dtype=np.float64)
    p = deproject(uv, d, K)
    z_axis = quat_to_matrix(np.asarray(quat_cam, dtype=np.float64).reshape(-1, 4))[:, :, 2]
    end = p - length_m * z_axis
    end_uv = np.where(end[:, 2:3] > 1e-6, project(np.where(end[:, 2:3] > 1e-6, end, 1.0), K), np.nan)
    return np.stack([uv, end_uv], 1)


# ---------------------------------------------------------------- inspect

def render_inspection(root: str | Path, shard: str | None = None, image: int | None = None,
                      depth_range: tuple[float, float] = (0.2, 1.5)) -> bytes:
    """PNG (INSPECT_SIZE_PX) of one image: noisy depth (jet), segmentation, and the visible contacts
    (green = successful, red = failed) with a short line towards where the gripper comes from."""
    from matplotlib.collections import LineCollection


    store = Store(root)
    keys = store.committed_keys(SCENES_STAGE)
    if not keys:
        raise FileNotFoundError(f"{root}: no committed {SCENES_STAGE} shard")
    shard = shard or keys[0]
    if shard not in keys:
        raise KeyError(f"shard {shard!r} is not committed; committed: {keys[:5]}{' …' if len(keys) > 5 else ''}")
    group = open_shard(store.unit_url(SCENES_STAGE, shard))
    offsets = read_grasp_offsets(group)
    n_images = len(offsets) - 1
    image = 0 if image is None else int(image)
    if not 0 <= image < n_images:
        raise IndexError(f"image {image} out of range: shard {shard} has {n_images} images")
    img = read_image(group, image)
    g = read_grasps_of_image(group, image, offsets)
    fig = _figure(INSPECT_SIZE_PX)
    axes = [fig.add_axes((0.01 + k / 3, 0.02, 1 / 3 - 0.02, 0.88)) for k in range(3)]
    axes[0].imshow(depth_to_jet(img["depth_noisy"], depth_range), interpolation="nearest")
    axes[0].set_title(f"noisy depth, jet over [{depth_range[0]}, {depth_range[1]}] m")
    seg = img["segmentation"].astype(np.int64)
    colours = np.array([[0, 0, 0], [110, 110, 110], [185, 160, 120]], dtype=np.uint8)
    rng = np.random.Generator(np.random.PCG64(7))  # fixed palette for the instances, same every run
    palette = np.concatenate([colours, rng.integers(60, 255, size=(max(int(seg.max()) - 2, 1), 3))]).astype(np.uint8)
    axes[1].imshow(palette[np.clip(seg, 0, len(palette) - 1)], interpolation="nearest")
    axes[1].set_title(f"segmentation ({int((np.unique(seg) >= SEG_FIRST_OBJECT).sum())} objects visible)")
    # contacts over the clean depth: visibility was judged on it, and noise drop-outs would hide the objects
    grey = np.clip(img["depth_clean"], depth_range[0], depth_range[1])
    axes[2].imshow(grey, cmap="gray", interpolation="nearest", vmin=depth_range[0], vmax=depth_range[1])
    succ = g["success"].astype(bool)
    segs = approach_segments(img["intrinsics"], g["uv"], g["contact_depth"], g["quat_cam"])
    ok = np.isfinite(segs).all(axis=(1, 2))
    for mask, colour, label in ((~succ, "#e41a1c", "failed"), (succ, "#4daf4a", "successful")):
        m = mask & ok
        axes[2].add_collection(LineCollection(segs[m], colors=colour, linewidths=0.8))
        axes[2].scatter(g["uv"][mask, 0], g["uv"][mask, 1], s=6, c=colour, label=f"{label} ({int(mask.sum())})")
    axes[2].set_xlim(-0.5, seg.shape[1] - 0.5)
    axes[2].set_ylim(seg.shape[0] - 0.5, -0.5)
    axes[2].legend(loc="lower right", fontsize=7)
    axes[2].set_title("visible contacts on clean depth; lines: approach")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{shard} image {image} (scene {img['scene']['scene_id']}, furniture {img['scene']['furniture_id']})",
                 fontsize=10)
    return _png(fig)


# ---------------------------------------------------------------- stats

def compute_stats(root: str | Path, beta_bin_deg: float = 5.0) -> dict:
    """Dataset statistics (plain numbers and arrays) over the committed shards of every split."""
    store = Store(root)
    splits: dict[str, dict] = {}
    beta_edges = bin_edges(0.0, 180.0, beta_bin_deg)
    n_beta = len(beta_edges) - 1
    beta_n = np.zeros(n_beta, np.int64)
    beta_pos = np.zeros(n_beta, np.int64)
    outcome_counts = np.zeros(max(OUTCOME_NAMES) + 1, np.int64)
    phi_img, phi_grasp, beta_grasp = [], [], []
    furn = {}
    furn_keys = set(store.committed_keys(FURNITURE_STAGE))
    density: list[tuple[str, float, float]] = []   # (furniture id, objects / m², images / m³) per scene
    for split, keys in committed_shards(root).items():
        row = {"shards": len(keys), "scenes": 0, "images": 0, "grasps": 0, "positives": 0}
        for key in keys:
            group = open_shard(store.unit_url(SCENES_STAGE, key))
            attrs = read_shard_attrs(group)
            g = read_all_grasps(group)
            offsets = np.asarray(group["images/grasp_offsets"][...], dtype=np.int64)
            scene_index = np.asarray(group["images/scene_index"][...])
            phi = np.degrees(camera_inclination(np.asarray(group["images/T_world_cam"][...])))
            n_img = len(offsets) - 1
            row["scenes"] += len(attrs.scenes)
            row["images"] += n_img
            row["grasps"] += len(g["success"])
            row["positives"] += int(g["success"].sum())
            b = np.clip(np.searchsorted(beta_edges, np.degrees(g["beta"]), side="right") - 1, 0, n_beta - 1)
            beta_n += np.bincount(b, minlength=n_beta)
            beta_pos += np.bincount(b[g["success"].astype(bool)], minlength=n_beta)
            outcome_counts += np.bincount(g["outcomes"].reshape(-1).astype(np.int64), minlength=len(outcome_counts))
            phi_img.append(phi)
            phi_grasp.append(np.repeat(phi, np.diff(offsets)))
            beta_grasp.append(np.degrees(g["beta"]))
            n_obj = np.diff(read_scene_objects(group)["object_offsets"])
            imgs_per_scene = np.bincount(scene_index, minlength=len(attrs.scenes))
            for s, rec in enumerate(attrs.scenes):
                fid = rec.furniture_id
                if fid not in furn and fid in furn_keys:
                    furn[fid] = read_annotation(store.unit_dir(FURNITURE_STAGE, fid))
                if fid in furn and furn[fid].wa > 0 and furn[fid].lv > 0:
                    density.append((fid, float(n_obj[s]) / furn[fid].wa, float(imgs_per_scene[s]) / furn[fid].lv))
        splits[split] = row
    outcome_total = int(outcome_counts.sum())
    return {
        "splits": splits, "beta_edges_deg": beta_edges, "beta_n": beta_n, "beta_pos": beta_pos,
        "outcome_counts": {OUTCOME_NAMES[c]: int(outcome_counts[c]) for c in sorted(OUTCOME_NAMES)},
        "outcome_total": outcome_total,
        "phi_image_deg": np.concatenate(phi_img) if phi_img else np.zeros(0),
        "phi_grasp_deg": np.concatenate(phi_grasp) if phi_grasp else np.zeros(0),
        "beta_grasp_deg": np.concatenate(beta_grasp) if beta_grasp else np.zeros(0),
        "density": density,
    }


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.1f}" if b else "-"


def stats_markdown(st: dict) -> str:
    lines = ["# Dataset statistics", "",
             "| split | shards | scenes | images | grasps | positives | grasps / image | positives / image | pr |",
             "|---|---|---|---|---|---|---|---|---|"]
    tot = {k: 0 for k in ("shards", "scenes", "images", "grasps", "positives")}
    for split in sorted(st["splits"]):
        r = st["splits"][split]
        for k in tot:
            tot[k] += r[k]
        lines.append(f"| {split} | {r['shards']} | {r['scenes']} | {r['images']} | {r['grasps']} | {r['positives']} | "
                     f"{_ratio(r['grasps'], r['images'])} | {_ratio(r['positives'], r['images'])} | "
                     f"{(r['positives'] / r['grasps']) if r['grasps'] else 0:.3f} |")
    lines.append(f"| all | {tot['shards']} | {tot['scenes']} | {tot['images']} | {tot['grasps']} | {tot['positives']} | "
                 f"{_ratio(tot['grasps'], tot['images'])} | {_ratio(tot['positives'], tot['images'])} | "
                 f"{(tot['positives'] / tot['grasps']) if tot['grasps'] else 0:.3f} |")
    lines += ["", "Thesis (§5.2.3): 108.6 visible grasps and 10.5 positives per image.", "",
              "## Outcome codes over all tested orientations (Fig. 5.15)", "", "| outcome | count | share |",
              "|---|---|---|"]
    for name, n in st["outcome_counts"].items():
        lines.append(f"| {name} | {n} | {n / st['outcome_total'] if st['outcome_total'] else 0:.3f} |")
    dens = st["density"]
    lines += ["", "## Density (Fig. 5.7, 5.9)", ""]
    if dens:
        o = np.array([d[1] for d in dens])
        im = np.array([d[2] for d in dens])
        lines += [f"- objects per m² of workspace: median {np.median(o):.1f} (thesis ≈ 6), range {o.min():.1f}–{o.max():.1f}",
                  f"- images per m³ of look-to volume: median {np.median(im):.0f} (thesis ≈ 100), "
                  f"range {im.min():.0f}–{im.max():.0f}", f"- scenes with a furniture annotation: {len(dens)}"]
    else:
        lines.append(f"- no {FURNITURE_STAGE} annotations found for the scenes' furniture")
    phi = st["phi_image_deg"]
    beta = st["beta_grasp_deg"]
    lines += ["", "## Coverage", ""]
    if len(phi):
        lines.append(f"- camera inclination φ per image: {phi.min():.1f}–{phi.max():.1f}° (median {np.median(phi):.1f}°)")
    if len(beta):
        lines.append(f"- grasp angle β: {beta.min():.1f}–{beta.max():.1f}° (median {np.median(beta):.1f}°)")
    lines += ["", "Plots: `grasps_per_beta.png`, `outcomes.png`, `density.png`, `coverage.png`."]
    return "\n".join(lines) + "\n"


def stats_figures(st: dict) -> dict[str, bytes]:
    """PNG bytes (STATS_SIZE_PX each) by file name."""
    out = {}
    edges = st["beta_edges_deg"]
    centres, widths = (edges[:-1] + edges[1:]) / 2, np.diff(edges)
    fig = _figure(STATS_SIZE_PX)
    ax = fig.add_axes((0.1, 0.12, 0.78, 0.8))
    ax.bar(centres, st["beta_n"], width=widths * 0.9, color="#9ecae1")
    ax.set_xlabel("β [deg]")
    ax.set_ylabel("visible grasps")
    ax2 = ax.twinx()
    n = st["beta_n"].astype(float)
    ax2.plot(centres, np.divide(st["beta_pos"], n, out=np.full_like(n, np.nan), where=n > 0), "o-", color="#d62728",
             markersize=3)
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("positivity rate")
    ax.set_title("grasps and positivity rate over β")
    out["grasps_per_beta.png"] = _png(fig)

    fig = _figure(STATS_SIZE_PX)
    ax = fig.add_axes((0.1, 0.3, 0.85, 0.62))
    names = list(st["outcome_counts"])
    total = max(st["outcome_total"], 1)
    ax.bar(np.arange(len(names)), [st["outcome_counts"][k] / total for k in names], color="#6baed6")
    ax.set_xticks(np.arange(len(names)), names, rotation=35, ha="right")
    ax.set_ylabel("share of tested orientations")
    ax.set_title("grasp-test outcome codes")
    out["outcomes.png"] = _png(fig)

    fig = _figure(STATS_SIZE_PX)
    ids = sorted({d[0] for d in st["density"]})
    for k, (label, col) in enumerate((("objects / m² of workspace", 1), ("images / m³ of look-to volume", 2))):
        ax = fig.add_axes((0.08 + 0.5 * k, 0.15, 0.38, 0.75))
        for j, fid in enumerate(ids):
            vals = [d[col] for d in st["density"] if d[0] == fid]
            ax.scatter(np.full(len(vals), j), vals, s=8, color="#3182bd")
        ax.set_xlabel("furniture unit")
        ax.set_title(label, fontsize=10)
    out["density.png"] = _png(fig)

    fig = _figure(STATS_SIZE_PX)
    ax = fig.add_axes((0.1, 0.12, 0.7, 0.8))
    h, xe, ye = np.histogram2d(st["phi_grasp_deg"], st["beta_grasp_deg"], bins=(np.arange(0, 181, 10), edges))
    im = ax.imshow(h.T, origin="lower", aspect="auto", extent=(xe[0], xe[-1], ye[0], ye[-1]), cmap="viridis")
    fig.colorbar(im, ax=ax, label="grasps")
    ax.set_xlabel("camera inclination φ [deg]")
    ax.set_ylabel("β [deg]")
    ax.set_title("coverage of (φ, β)")
    out["coverage.png"] = _png(fig)
    return out


def write_stats(root: str | Path, out_dir: Path) -> list[Path]:
    """Write summary.md and the plots into ``out_dir``; returns the written paths."""
    st = compute_stats(root)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "summary.md"]
    written[0].write_text(stats_markdown(st))
    for name, png in stats_figures(st).items():
        (out_dir / name).write_bytes(png)
        written.append(out_dir / name)
    return written


# ---------------------------------------------------------------- export

EXPORT_FORMATS = ("gpnetplus",)


def export_dataset(root: str | Path, out_dir: Path, fmt: str = "gpnetplus") -> dict[str, int]:
    """Export every split's committed shards; returns images written per split."""
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; allowed: {list(EXPORT_FORMATS)}")
    store = Store(root)
    out = {}
    for split, keys in sorted(committed_shards(root).items()):
        out[split] = export_split([store.unit_dir(SCENES_STAGE, k) for k in keys], Path(out_dir) / split)
    return out


# ---------------------------------------------------------------- typer commands

def inspect(root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
            out: Annotated[Path, typer.Option("--out", "-o", help="Output PNG.")] = Path("inspect.png"),
            shard: Annotated[str | None, typer.Option(help="Shard (scenes.simulate unit key); default: first.")] = None,
            image: Annotated[int | None, typer.Option(help="Image row within the shard; default 0.")] = None) -> None:
    """Noisy depth (jet), segmentation and visible grasp contacts of one image."""
    try:
        png = render_inspection(root, shard, image)
    except (FileNotFoundError, KeyError, IndexError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(png)
    typer.echo(f"wrote {out}")


def stats(root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
          out_dir: Annotated[Path, typer.Option("--out", "-o", help="Output directory.")] = Path("stats")) -> None:
    """Plots and a Markdown summary of the dataset (counts, positivity over β, outcomes, densities, coverage)."""
    for p in write_stats(root, out_dir):
        typer.echo(f"wrote {p}")


def export(root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
           out_dir: Annotated[Path, typer.Option("--out", "-o", help="Output directory (one folder per split).")],
           format: Annotated[str, typer.Option("--format", help="Target layout.")] = "gpnetplus") -> None:
    """Write the dataset in another tool's layout (gpnetplus: the GP-net+ training code's files)."""
    try:
        counts = export_dataset(root, out_dir, format)
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    for split, n in counts.items():
        typer.echo(f"{split}: {n} images -> {out_dir / split}")


def register(app: typer.Typer) -> None:
    """Add ``inspect``, ``stats`` and ``export`` to the main app."""
    app.command(name="inspect")(inspect)
    app.command(name="stats")(stats)
    app.command(name="export")(export)
