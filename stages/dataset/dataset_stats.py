"""Dataset statistics of a root (``homegrasp stats``): counts per split, positivity over beta,
outcome codes, object and image densities, (phi, beta) coverage; a Markdown summary and plots
(``STATS_SIZE_PX`` each) that the thesis' figures 5.7, 5.9 and 5.15 compare against, and the
calibration table (``calibration_rows``): each headline statistic next to the thesis's figure,
with the section it comes from (``THESIS``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from homegrasp.pipeline.io.dataset_root import SCENES_STAGE, committed_shards
from homegrasp.pipeline.io.figures import figure, png_bytes
from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.io.shards import open_shard, read_all_grasps, read_scene_objects, read_shard_attrs
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.balance import bin_edges
from homegrasp.schemas.conventions import camera_inclination
from homegrasp.schemas.outcomes import OUTCOME_NAMES

FURNITURE_STAGE = "furniture.annotate"
STATS_SIZE_PX = (800, 500)

# The thesis's figures for its domestic dataset (chapter 5), with where they stand. pr is not
# printed in the thesis: it is 10.5 / 108.6. The thesis reports no outcome shares of its
# dataset's tested orientations; Fig. 5.15 (§5.5.3) counts the failures of GP-net+'s own
# proposals in sim-domestic, of which only "failed to grasp" (24.7 %) is given in the text.
THESIS: dict[str, tuple[float | None, str]] = {
    "visible_grasps_per_image": (108.6, "§5.2.3 (SPEC §6): 542,055 images, 108.6 visible grasps each"),
    "positives_per_image": (10.5, "§5.2.3 (SPEC §6): 10.5 of them successful"),
    "pr": (10.5 / 108.6, "§5.2.3: 10.5 / 108.6"),
    "objects_per_m2": (6.0, "§5.2.2, Fig. 5.7: median about 6 objects / m² of workspace"),
    "images_per_m3": (100.0, "§5.2.2, Fig. 5.9: median about 100 images / m³ of look-to volume"),
    "share_success": (None, "not reported for the dataset"),
    "share_failed_to_grasp": (None, "not reported for the dataset (Fig. 5.15, §5.5.3: 24.7 % of GP-net+'s "
                                    "proposals in sim-domestic)"),
}


def compute_stats(root: str | Path, beta_bin_deg: float = 5.0) -> dict:
    """Dataset statistics (plain numbers and arrays) over the committed shards of every split."""
    store = open_store(root)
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


def headline(st: dict) -> dict[str, float | None]:
    """The calibration statistics of ``compute_stats`` output over all splits: visible grasps
    and positives per image, pr (positives / visible grasps), medians of objects per m² and
    images per m³ over scenes (None without furniture annotations), and ``share_<outcome>``
    for every outcome code (share of all tested orientations)."""
    tot = {k: sum(r[k] for r in st["splits"].values()) for k in ("images", "grasps", "positives")}
    out: dict[str, float | None] = {
        "images": float(tot["images"]),
        "visible_grasps_per_image": tot["grasps"] / tot["images"] if tot["images"] else None,
        "positives_per_image": tot["positives"] / tot["images"] if tot["images"] else None,
        "pr": tot["positives"] / tot["grasps"] if tot["grasps"] else None,
        "objects_per_m2": float(np.median([d[1] for d in st["density"]])) if st["density"] else None,
        "images_per_m3": float(np.median([d[2] for d in st["density"]])) if st["density"] else None,
    }
    total = st["outcome_total"]
    for name, n in st["outcome_counts"].items():
        out[f"share_{name}"] = n / total if total else None
    return out


def calibration_rows(st: dict) -> list[tuple[str, float | None, float | None, str]]:
    """(statistic, this dataset, the thesis (None: not reported), where the thesis says it),
    for each ``headline`` statistic in ``THESIS`` order, then the other outcome shares."""
    ours = headline(st)
    names = list(THESIS) + [k for k in ours if k.startswith("share_") and k not in THESIS]
    return [(k, ours.get(k), *THESIS.get(k, (None, "not reported for the dataset"))) for k in names]


def _fmt(v: float | None, name: str) -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if name == "pr" or name.startswith("share_") else f"{v:.1f}"


def calibration_markdown(st: dict) -> str:
    """The calibration table (``calibration_rows``) as Markdown lines, no trailing newline."""
    lines = ["| statistic | this dataset | thesis | thesis source |", "|---|---|---|---|"]
    for name, ours, thesis, ref in calibration_rows(st):
        lines.append(f"| {name} | {_fmt(ours, name)} | {_fmt(thesis, name)} | {ref} |")
    return "\n".join(lines)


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
    lines += ["", "## Against the thesis", "", calibration_markdown(st), "",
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
    fig = figure(STATS_SIZE_PX)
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
    out["grasps_per_beta.png"] = png_bytes(fig)

    fig = figure(STATS_SIZE_PX)
    ax = fig.add_axes((0.1, 0.3, 0.85, 0.62))
    names = list(st["outcome_counts"])
    total = max(st["outcome_total"], 1)
    ax.bar(np.arange(len(names)), [st["outcome_counts"][k] / total for k in names], color="#6baed6")
    ax.set_xticks(np.arange(len(names)), names, rotation=35, ha="right")
    ax.set_ylabel("share of tested orientations")
    ax.set_title("grasp-test outcome codes")
    out["outcomes.png"] = png_bytes(fig)

    fig = figure(STATS_SIZE_PX)
    ids = sorted({d[0] for d in st["density"]})
    for k, (label, col) in enumerate((("objects / m² of workspace", 1), ("images / m³ of look-to volume", 2))):
        ax = fig.add_axes((0.08 + 0.5 * k, 0.15, 0.38, 0.75))
        for j, fid in enumerate(ids):
            vals = [d[col] for d in st["density"] if d[0] == fid]
            ax.scatter(np.full(len(vals), j), vals, s=8, color="#3182bd")
        ax.set_xlabel("furniture unit")
        ax.set_title(label, fontsize=10)
    out["density.png"] = png_bytes(fig)

    fig = figure(STATS_SIZE_PX)
    ax = fig.add_axes((0.1, 0.12, 0.7, 0.8))
    h, xe, ye = np.histogram2d(st["phi_grasp_deg"], st["beta_grasp_deg"], bins=(np.arange(0, 181, 10), edges))
    im = ax.imshow(h.T, origin="lower", aspect="auto", extent=(xe[0], xe[-1], ye[0], ye[-1]), cmap="viridis")
    fig.colorbar(im, ax=ax, label="grasps")
    ax.set_xlabel("camera inclination φ [deg]")
    ax.set_ylabel("β [deg]")
    ax.set_title("coverage of (φ, β)")
    out["coverage.png"] = png_bytes(fig)
    return out


def write_stats(root: str | Path, out_dir: Path, st: dict | None = None) -> list[Path]:
    """Write summary.md and the plots of ``st`` (default: ``compute_stats(root)``) into
    ``out_dir``; returns the written paths."""
    st = compute_stats(root) if st is None else st
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "summary.md"]
    written[0].write_text(stats_markdown(st))
    for name, png in stats_figures(st).items():
        (out_dir / name).write_bytes(png)
        written.append(out_dir / name)
    return written
