"""Hull bound on real meshes: the OCRTOC visual meshes of ``../shared/data`` decomposed by
our CoACD (their shipped ``collision.obj`` pieces ignored), measured against the visual
mesh (issue 20: p99 <= 2 mm and max <= 4 mm, or a ``hull deviation`` note).

Per object, with one CoACD cache for the run: ``prepare_object`` with the old default
(``coacd_refine: []``, the ``fast`` profile only), then with the configured refinement
(``objects.coacd_refine``, each candidate also tightened where ``objects.hull_tighten``; the
``fast`` hulls come from the cache, so the second CPU figure is what the refinement adds). Reported per object: hull count, p99 / max
outward deviation (mm), the share above 2 mm, CPU-s of each pass, the notes about hulls;
and the share of objects within the bound without a note. Prints a JSON document and a
one-line summary; ``--out FILE`` also writes the JSON there.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/hull_bound.py [--names mug,bowl] [--cache DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from homegrasp.object_sets import ObjectEntry, resolve_set, write_set_manifests  # noqa: E402
from homegrasp.pipeline.stage import UnitRejected  # noqa: E402
from homegrasp.schemas.config import load_config  # noqa: E402
from homegrasp.stages.objects.object_preparation import prepare_object  # noqa: E402

OCRTOC_DIR = REPO.parent / "shared" / "data" / "objects" / "ocrtoc"


def ocrtoc_visual_manifest(directory: Path, ocrtoc_dir: Path = OCRTOC_DIR, mass: dict | None = None,
                           names: list[str] | None = None) -> str:
    """Write a manifest of the OCRTOC *visual* meshes (``*/textured.obj``: no collision pieces,
    so our CoACD decomposes them) into ``directory``; returns its path."""
    root = Path(ocrtoc_dir).resolve()
    all_names = sorted(p.parent.name for p in root.glob("*/textured.obj"))
    keep = all_names if names is None else [n for n in all_names if n in names]
    sets = {"ocrtoc-visual": {"name": "ocrtoc-visual", "root": str(root),
                              "source": {"kind": "dir", "glob": "*/textured.obj", "name_from": "parent"},
                              "scale": {"rule": "keep"}, "mass": mass or {"rule": "density", "density": 500.0},
                              "exclude": [n for n in all_names if n not in keep],
                              "split": {"rule": "explicit", "train": keep}}}
    return write_set_manifests(directory, sets)[0]


def _prepare(entry: ObjectEntry, config, cache: Path) -> dict:
    t0 = time.process_time()
    try:
        rec, _files = prepare_object(entry, config, cache)
    except UnitRejected as exc:
        return {"rejected": str(exc), "cpu_s": round(time.process_time() - t0, 2)}
    d = rec.hull_deviation
    return {"cpu_s": round(time.process_time() - t0, 2), "decomposition": rec.decomposition, "n_hulls": rec.n_hulls,
            "p99_mm": round(1000 * d.p99_m, 2), "max_mm": round(1000 * d.max_m, 2),
            "share_above_2mm": round(d.share_above, 4), "signed": d.signed,
            "notes": [n for n in rec.notes if "hull" in n or "wall" in n or "repaired" in n]}


def _median(values: list) -> float | None:
    v = sorted(x for x in values if x is not None)
    return None if not v else float(v[len(v) // 2] if len(v) % 2 else (v[len(v) // 2 - 1] + v[len(v) // 2]) / 2)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--names", default=None, help="comma-separated OCRTOC names (default: all 20)")
    ap.add_argument("--cache", type=Path, default=None, help="CoACD cache directory (default: a fresh one)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if not OCRTOC_DIR.is_dir():  # a fresh checkout without ../shared: say so, exit 0 (``make bench``)
        text = json.dumps({"skipped": f"{OCRTOC_DIR.name}: ../shared/data/objects/ocrtoc not found"})
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(text + "\n")
        print(text)
        print("hull_bound: skipped (no OCRTOC meshes in ../shared/data)")
        return
    work = Path(tempfile.mkdtemp(prefix="hg-bench-hull-"))
    cache = args.cache or work / "cache"
    manifest = ocrtoc_visual_manifest(work / "sets", names=args.names.split(",") if args.names else None)
    entries = resolve_set(manifest)
    old = load_config("default", overrides={"objects": {"coacd_refine": []}})
    new = load_config("default")
    rows = []
    for e in entries:
        row = {"id": e.id, "old": _prepare(e, old, cache), "new": _prepare(e, new, cache)}
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    bound = (new.objects.hull_p99_bound_m * 1000, new.objects.hull_max_bound_m * 1000)

    def within(r: dict) -> bool:
        return "p99_mm" in r and r["p99_mm"] <= bound[0] and r["max_mm"] <= bound[1]

    n = len(rows)
    result = {"objects": n, "bound_mm": bound, "coacd_refine": list(new.objects.coacd_refine),
              "old_within": sum(within(r["old"]) for r in rows), "new_within": sum(within(r["new"]) for r in rows),
              "new_noted": sum(any(x.startswith("hull deviation") for x in r["new"].get("notes", [])) for r in rows),
              "new_rejected": sum("rejected" in r["new"] for r in rows),
              "new_tightened": sum(any(x.startswith("hulls tightened") for x in r["new"].get("notes", [])) for r in rows),
              "hulls_old_median": _median([r["old"].get("n_hulls") for r in rows]),
              "hulls_new_median": _median([r["new"].get("n_hulls") for r in rows]),
              "old_cpu_s": round(sum(r["old"]["cpu_s"] for r in rows), 1),
              "new_extra_cpu_s": round(sum(r["new"]["cpu_s"] for r in rows), 1),
              "per_object": rows}
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    print(f"hull_bound: {result['new_within']}/{n} within {bound[0]:g}/{bound[1]:g} mm without a note "
          f"(fast only: {result['old_within']}/{n}), {result['new_noted']} noted, {result['new_rejected']} rejected, "
          f"{result['new_tightened']} with tightened hulls; hulls median {result['hulls_old_median']} -> "
          f"{result['hulls_new_median']}; "
          f"CoACD+prepare CPU-s fast {result['old_cpu_s']}, refinement adds {result['new_extra_cpu_s']}")


if __name__ == "__main__":
    main()
