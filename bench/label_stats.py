"""Label statistics of a dataset root: the β lattice test of issue 9 (item 6) and the
thesis statistics (§5.2.3, Fig. 5.7, 5.9, 5.15), read with the project's readers.

β lattice (grasp angle β = angle between the stored grasp z-axis and world −z):
- ``lattice_share``: share of positives within ``--lattice-tol-deg`` (1°) of a multiple of
  30° (a smooth β gives 2·1/30 = 6.7 %; a fixed ω = 0 rule on upright objects puts the
  positives on the 30° lattice of the 12 tested orientations). Target ≤ 10 %.
- ``max_neighbour_ratio``: over neighbouring 5° β bins below 90° that both hold
  ≥ ``--min-records`` (200) records with positivity rates ≥ ``--min-rate`` (0.05), the
  largest ratio of their rates. Target ≤ 3.
Thesis statistics (``stages.dataset.dataset_stats.compute_stats``, the numbers of ``homegrasp
stats``): visible grasps and positives per image, outcome-code shares over all tested
orientations, objects per m² of workspace and images per m³ of look-to volume (medians
over scenes).

Prints one summary line and writes JSON (``--out``, default bench/results/label_stats.json).
Without a dataset at ROOT (default ``data``, what ``make dataset`` writes) it says so,
writes ``{"skipped": ...}`` and exits 0, so ``make bench`` runs on a fresh checkout.

    .venv/bin/python bench/label_stats.py [ROOT] [--out FILE] [--split train]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

LATTICE_DEG = 30.0
BIN_DEG = 5.0


def beta_records(root: Path, split: str | None) -> dict[str, np.ndarray]:
    """β (deg), ψ (deg), success and stored orientation index of every visible grasp record."""
    from homegrasp.pipeline.io.dataset_root import SCENES_STAGE, committed_shards
    from homegrasp.pipeline.io.shards import open_shard, read_all_grasps
    from homegrasp.pipeline.store import open_store

    store = open_store(root)
    cols: dict[str, list[np.ndarray]] = {"beta": [], "psi": [], "success": [], "orientation_index": [], "grasp_key": []}
    n_shards = 0
    for s, keys in committed_shards(root).items():
        if split is not None and s != split:
            continue
        for key in keys:
            g = read_all_grasps(open_shard(store.unit_dir(SCENES_STAGE, key)))
            cols["beta"].append(np.degrees(g["beta"].astype(np.float64)))
            cols["psi"].append(np.degrees(g["psi"].astype(np.float64)))
            cols["success"].append(g["success"].astype(bool))
            cols["orientation_index"].append(g["orientation_index"].astype(np.int64))
            # One tested grasp (and run) of one instance is seen in many images: its id.
            ids = np.stack([np.full(len(g["success"]), n_shards), g["instance"], g["grasp_index"], g["run_index"]], 1)
            cols["grasp_key"].append(ids.astype(np.int64))
            n_shards += 1
    if not cols["grasp_key"]:
        cols["grasp_key"] = [np.zeros((0, 4), np.int64)]
    return {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in cols.items()}


def lattice_share(beta_deg: np.ndarray, tol_deg: float = 1.0, step_deg: float = LATTICE_DEG) -> float:
    """Share of angles (deg) within ``tol_deg`` of a multiple of ``step_deg`` (NaN if empty)."""
    if len(beta_deg) == 0:
        return float("nan")
    off = np.abs(beta_deg - step_deg * np.round(beta_deg / step_deg))
    return float((off <= tol_deg).mean())


def beta_bins(beta_deg: np.ndarray, success: np.ndarray, width_deg: float = BIN_DEG,
              grasp_key: np.ndarray | None = None) -> list[dict]:
    """Per β bin over [0, 180): lower edge (deg), records, positives, rate; with ``grasp_key``
    ((n, k) int ids of the tested grasp behind each record) also the distinct grasps and
    distinct positive grasps (a grasp seen in many images is one physical trial)."""
    edges = np.arange(0.0, 180.0 + 1e-9, width_deg)
    b = np.clip(np.searchsorted(edges, beta_deg, side="right") - 1, 0, len(edges) - 2)
    n = np.bincount(b, minlength=len(edges) - 1)
    p = np.bincount(b[success], minlength=len(edges) - 1)
    out = [{"lo_deg": float(edges[i]), "n": int(n[i]), "pos": int(p[i]),
            "rate": (float(p[i] / n[i]) if n[i] else None)} for i in range(len(edges) - 1)]
    if grasp_key is not None:
        for i, row in enumerate(out):
            m = b == i
            row["distinct"] = int(len(np.unique(grasp_key[m], axis=0))) if m.any() else 0
            row["distinct_pos"] = int(len(np.unique(grasp_key[m & success], axis=0))) if (m & success).any() else 0
    return out


def neighbour_ratios(bins: list[dict], below_deg: float, min_records: int, min_rate: float) -> list[dict]:
    """Rate ratios (larger / smaller) of neighbouring bins below ``below_deg`` that both qualify."""
    out = []
    for a, b in zip(bins[:-1], bins[1:]):
        if b["lo_deg"] + BIN_DEG > below_deg + 1e-9:
            break
        ok = all(x["n"] >= min_records and x["rate"] is not None and x["rate"] >= min_rate for x in (a, b))
        if ok:
            out.append({"bins_deg": [a["lo_deg"], b["lo_deg"]], "rates": [a["rate"], b["rate"]],
                        "ratio": max(a["rate"], b["rate"]) / min(a["rate"], b["rate"]),
                        "distinct_pos": [a.get("distinct_pos"), b.get("distinct_pos")]})
    return out


def label_stats(root: Path, split: str | None = None, tol_deg: float = 1.0, min_records: int = 200,
                min_rate: float = 0.05) -> dict:
    from homegrasp.stages.dataset.dataset_stats import compute_stats

    rec = beta_records(root, split)
    beta, success = rec["beta"], rec["success"]
    bins = beta_bins(beta, success, grasp_key=rec["grasp_key"])
    ratios = neighbour_ratios(bins, 90.0, min_records, min_rate)
    st = compute_stats(root)
    rows = [r for s, r in st["splits"].items() if split is None or s == split]
    images = sum(r["images"] for r in rows)
    grasps = sum(r["grasps"] for r in rows)
    positives = sum(r["positives"] for r in rows)
    dens = st["density"]
    total = max(st["outcome_total"], 1)
    out = {
        "root": str(root), "split": split or "all",
        "records": int(len(beta)), "positives": int(success.sum()),
        "distinct_grasps": int(len(np.unique(rec["grasp_key"], axis=0))),
        "lattice_tol_deg": tol_deg,
        "lattice_share_positives": lattice_share(beta[success], tol_deg),
        "lattice_share_failures": lattice_share(beta[~success], tol_deg),
        "lattice_share_smooth": 2 * tol_deg / LATTICE_DEG,
        "failures_stored_at_omega0": float((rec["orientation_index"][~success] == 0).mean()) if (~success).any() else None,
        "max_neighbour_ratio_below_90": max((r["ratio"] for r in ratios), default=None),
        "neighbour_pairs": ratios,
        "beta_bins": bins,
        "images": images, "grasps_per_image": grasps / images if images else None,
        "positives_per_image": positives / images if images else None,
        "positivity_rate": positives / grasps if grasps else None,
        "outcome_shares": {k: v / total for k, v in st["outcome_counts"].items()},
        "tested_orientations": st["outcome_total"],
        "objects_per_m2_median": float(np.median([d[1] for d in dens])) if dens else None,
        "images_per_m3_median": float(np.median([d[2] for d in dens])) if dens else None,
        "scenes_with_density": len(dens),
        "thesis": {"grasps_per_image": 108.6, "positives_per_image": 10.5, "objects_per_m2": 6, "images_per_m3": 100},
    }
    out["pass_lattice"] = bool(out["lattice_share_positives"] <= 0.10)
    out["pass_neighbours"] = bool(out["max_neighbour_ratio_below_90"] is None or out["max_neighbour_ratio_below_90"] <= 3.0)
    return out


def summary_line(r: dict) -> str:
    f = lambda x, fmt: (fmt % x) if x is not None else "-"  # noqa: E731
    return (f"label_stats {r['split']}: {r['records']} records, {r['positives']} positives; "
            f"positives within {r['lattice_tol_deg']:g} deg of 30k: {100 * r['lattice_share_positives']:.1f} % "
            f"(smooth {100 * r['lattice_share_smooth']:.1f} %, target <= 10 %); "
            f"max neighbouring-bin ratio below 90 deg {f(r['max_neighbour_ratio_below_90'], '%.2f')} (target <= 3); "
            f"{f(r['grasps_per_image'], '%.1f')} grasps / {f(r['positives_per_image'], '%.1f')} positives per image; "
            f"{f(r['objects_per_m2_median'], '%.1f')} objects/m2, {f(r['images_per_m3_median'], '%.0f')} images/m3")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=str(REPO / "data"), help="Dataset root (default: data).")
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "label_stats.json"))
    ap.add_argument("--split", default=None, help="Only this split (default: all).")
    ap.add_argument("--lattice-tol-deg", type=float, default=1.0)
    ap.add_argument("--min-records", type=int, default=200)
    ap.add_argument("--min-rate", type=float, default=0.05)
    args = ap.parse_args(argv)
    root = Path(args.root)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not (root / "zarr.json").is_file():
        msg = f"label_stats: no dataset root at {root} (generate one: make dataset SPLIT=train); skipped"
        out.write_text(json.dumps({"skipped": msg}, indent=1) + "\n")
        print(msg)
        return 0
    r = label_stats(root, args.split, args.lattice_tol_deg, args.min_records, args.min_rate)
    out.write_text(json.dumps(r, indent=1) + "\n")
    print(summary_line(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
