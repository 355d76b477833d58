"""Balancing and sub-sampling of the stored grasp records (SPEC §7, thesis §3.3.2).

Works on the visible grasp records of the committed ``scenes.simulate`` shards of one
split, without re-rendering, and writes a selection index. Steps:

1. optionally drop records with psi >= psi_max_deg (90°: the approach must point away
   from the camera origin, so the grasp is seen from the front);
2. per beta bin (5°), move the positivity rate pr toward pr* with the thesis's rates
   ``rate_neg = (pr/pr* - pr) / (1 - pr)``, ``rate_pos = 1 / rate_neg``, both capped at 1
   (never duplicate), keeping exactly ``round(rate * n)`` records of each class chosen
   uniformly at random (exact counts, so a bin lands on pr* up to rounding);
3. sub-sample to the same count in every (phi, beta) cell, phi = camera inclination
   relative to the workspace normal (world +z). The cell draw is stratified by class at
   the cell's beta-bin rate from step 2: a plain random draw would let pr drift wherever
   pr depends on phi, undoing step 2.

Angles are handled in degrees only for binning (config), radians everywhere else.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from homegrasp.pipeline.io.balance import REPORT_FILES, read_selection, write_report, write_selection
from homegrasp.pipeline.io.zarr_groups import read_arrays, read_group
from homegrasp.pipeline.stage import Stage, UnitContext, UnitLayout, UnitRejected
from homegrasp.schemas.balance import (
    BALANCE_SCHEMA_VERSION,
    SELECTION_LAYOUT,
    BalanceAttrs,
    BetaBinStats,
    bin_edges,
)
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.config.balance import BalanceConfig
from homegrasp.schemas.conventions import camera_inclination
from homegrasp.schemas.tolerances import ROUNDING_SLACK

SCENES_STAGE = "scenes.simulate"


# ---------------------------------------------------------------- pure functions

def bin_index(angle_rad: np.ndarray, edges_deg: np.ndarray) -> np.ndarray:
    """(n,) angles (rad) -> (n,) int64 bin of ``edges_deg``; -1 outside [edges[0], edges[-1]].

    Bins are half-open [lo, hi) except the last, which includes its upper edge.
    """
    deg = np.degrees(np.asarray(angle_rad, dtype=np.float64))
    idx = np.searchsorted(edges_deg, deg, side="right") - 1
    idx = np.where(deg == edges_deg[-1], len(edges_deg) - 2, idx)
    outside = (deg < edges_deg[0]) | (deg > edges_deg[-1]) | ~np.isfinite(deg)
    return np.where(outside, -1, idx).astype(np.int64)


def positivity_rates(n: np.ndarray, n_pos: np.ndarray, target: float) -> tuple[np.ndarray, np.ndarray]:
    """Thesis §3.3.2 sampling rates per bin.

    n, n_pos: (b,) int record and positive counts per bin; target: pr* in (0, 1).
    Returns (rate_neg, rate_pos), (b,) float64 in [0, 1]. A bin with pr = 0 gets
    rate_neg = 0 and a bin with pr = 1 rate_pos = 0 (neither can reach pr*, so the
    formula empties them); empty bins get rates 1.
    """
    n = np.asarray(n, dtype=np.float64)
    pr = np.divide(np.asarray(n_pos, dtype=np.float64), n, out=np.zeros_like(n), where=n > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate_neg = np.where(pr < 1.0, (pr / target - pr) / (1.0 - pr), np.inf)
        rate_pos = np.where(rate_neg > 0.0, 1.0 / rate_neg, np.inf)
    rate_neg = np.minimum(rate_neg, 1.0)
    rate_pos = np.minimum(rate_pos, 1.0)
    empty = n == 0
    return np.where(empty, 1.0, rate_neg), np.where(empty, 1.0, rate_pos)


def _take(rng: np.random.Generator, idx: np.ndarray, k: int) -> np.ndarray:
    """k of the indices ``idx`` uniformly without replacement (sorted for determinism of the output)."""
    if k >= len(idx):
        return idx
    return np.sort(rng.choice(idx, size=k, replace=False))


def adjust_positivity(beta_bin: np.ndarray, success: np.ndarray, n_bins: int, target: float,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 2: drop records at random per beta bin so each bin's pr moves to ``target``.

    beta_bin: (n,) int64 bin per record (-1 = outside, dropped); success: (n,) bool.
    Returns (keep (n,) bool, rate_neg (n_bins,), rate_pos (n_bins,)). Keeps exactly
    round(rate * count) records of each class of each bin; never duplicates.
    """
    beta_bin = np.asarray(beta_bin)
    success = np.asarray(success, dtype=bool)
    inside = beta_bin >= 0
    n = np.bincount(beta_bin[inside], minlength=n_bins)
    n_pos = np.bincount(beta_bin[inside], weights=success[inside], minlength=n_bins).astype(np.int64)
    rate_neg, rate_pos = positivity_rates(n, n_pos, target)
    keep = np.zeros(len(beta_bin), dtype=bool)
    order = np.argsort(beta_bin, kind="stable")
    starts = np.searchsorted(beta_bin[order], np.arange(n_bins + 1))
    for b in range(n_bins):
        rows = order[starts[b]:starts[b + 1]]
        for cls, rate in ((True, rate_pos[b]), (False, rate_neg[b])):
            idx = rows[success[rows] == cls]
            keep[_take(rng, idx, int(np.rint(rate * len(idx))))] = True
    return keep, rate_neg, rate_pos


def uniform_cells(cell: np.ndarray, success: np.ndarray, cell_pr: np.ndarray, cell_group: np.ndarray,
                  min_cell_records: int, cell_target: int | None,
                  rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """Step 3: sub-sample to the same count T in every kept (phi, beta) cell.

    cell: (n,) int64 cell id per record (-1 = none: dropped); success: (n,) bool;
    cell_pr: (n_cells,) positivity rate each cell's draw is stratified at (its beta
    bin's rate after step 2); cell_group: (n_cells,) int64 beta bin of each cell.
    Cells with fewer than ``min_cell_records`` records are dropped. T = ``cell_target``
    or, by default, the largest count every kept cell can supply at its rate without
    duplicates. Within a group the positives T * pr per cell are rounded so that the
    group total is the rounded exact total (the extra ones go to random cells), which
    keeps each beta bin's pr within 1 / (2 * T * cells) of the rate.
    Returns (keep (n,) bool, T).
    """
    cell = np.asarray(cell)
    success = np.asarray(success, dtype=bool)
    n_cells = len(cell_pr)
    inside = cell >= 0
    n = np.bincount(cell[inside], minlength=n_cells)
    n_pos = np.bincount(cell[inside], weights=success[inside], minlength=n_cells).astype(np.int64)
    n_neg = n - n_pos
    p = np.asarray(cell_pr, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        capacity = np.minimum(np.where(p > 0, n_pos / p, np.inf), np.where(p < 1, n_neg / (1 - p), np.inf))
    capacity = np.floor(np.minimum(capacity, n) + ROUNDING_SLACK).astype(np.int64)
    kept = (n >= min_cell_records) & (capacity > 0)
    keep = np.zeros(len(cell), dtype=bool)
    if not kept.any():
        return keep, 0
    target = int(cell_target) if cell_target is not None else int(capacity[kept].min())
    k = np.where(kept, np.minimum(target, capacity), 0)
    expected = k * p
    k_pos = np.floor(expected + ROUNDING_SLACK).astype(np.int64)
    group = np.asarray(cell_group)
    for g in np.unique(group[kept]):
        members = np.flatnonzero(kept & (group == g))
        extra = int(np.rint(expected[members].sum())) - int(k_pos[members].sum())
        room = members[k_pos[members] < np.minimum(n_pos[members], k[members])]
        if extra > 0 and len(room):
            k_pos[_take(rng, room, min(extra, len(room)))] += 1
    k_pos = np.clip(k_pos, k - n_neg, n_pos)
    order = np.argsort(cell, kind="stable")
    starts = np.searchsorted(cell[order], np.arange(n_cells + 1))
    for c in np.flatnonzero(kept):
        rows = order[starts[c]:starts[c + 1]]
        keep[_take(rng, rows[success[rows]], int(k_pos[c]))] = True
        keep[_take(rng, rows[~success[rows]], int(k[c] - k_pos[c]))] = True
    return keep, target


@dataclass(frozen=True)
class BalanceResult:
    keep: np.ndarray            # (n,) bool final selection
    masks: dict[str, np.ndarray]  # "before", "after_psi", "after_positivity", "after": (n,) bool
    beta_bin: np.ndarray        # (n,) int64
    phi_bin: np.ndarray         # (n,) int64
    beta_edges_deg: np.ndarray
    phi_edges_deg: np.ndarray
    rate_neg: np.ndarray        # (n_beta,)
    rate_pos: np.ndarray
    cell_target: int
    notes: tuple[str, ...]


def balance_records(beta: np.ndarray, psi: np.ndarray, success: np.ndarray, phi: np.ndarray,
                    cfg: BalanceConfig, rng: np.random.Generator) -> BalanceResult:
    """Run steps 1-3 on one split's grasp records.

    beta, psi, phi: (n,) radians (grasp-z vs world +z, grasp-z vs principal ray,
    camera inclination of the record's image); success: (n,) bool.
    """
    success = np.asarray(success, dtype=bool)
    n = len(beta)
    notes: list[str] = []
    beta_edges = bin_edges(*cfg.beta_range_deg, cfg.beta_bin_deg)
    phi_edges = bin_edges(*cfg.phi_range_deg, cfg.phi_bin_deg)
    beta_bin = bin_index(beta, beta_edges)
    phi_bin = bin_index(phi, phi_edges)
    n_beta, n_phi = len(beta_edges) - 1, len(phi_edges) - 1

    before = np.ones(n, dtype=bool)
    after_psi = before.copy()
    if cfg.drop_psi_ge_90:
        after_psi &= np.asarray(psi) < np.radians(cfg.psi_max_deg)
    binned = (beta_bin >= 0) & (phi_bin >= 0)
    if (after_psi & ~binned).any():
        notes.append(f"{int((after_psi & ~binned).sum())} records outside the beta/phi ranges dropped")
    after_psi &= binned

    if cfg.adjust_positivity:
        kept, rate_neg, rate_pos = adjust_positivity(np.where(after_psi, beta_bin, -1), success, n_beta,
                                                     cfg.target_positivity, rng)
        after_pr = after_psi & kept
    else:
        after_pr = after_psi.copy()
        rate_neg = rate_pos = np.ones(n_beta)

    cell_target = 0
    if cfg.uniform_phi_beta:
        b = beta_bin[after_pr]
        bin_n = np.bincount(b, minlength=n_beta)
        bin_pos = np.bincount(b, weights=success[after_pr], minlength=n_beta)
        pr_bin = np.divide(bin_pos, bin_n, out=np.zeros(n_beta), where=bin_n > 0)
        cell = np.where(after_pr, phi_bin * n_beta + beta_bin, -1)
        kept, cell_target = uniform_cells(cell, success, np.tile(pr_bin, n_phi), np.tile(np.arange(n_beta), n_phi),
                                          cfg.min_cell_records, cfg.cell_target, rng)
        after = after_pr & kept
        if cell_target == 0:
            notes.append(f"no (phi, beta) cell has >= {cfg.min_cell_records} records: selection is empty")
    else:
        after = after_pr.copy()
    masks = {"before": before, "after_psi": after_psi, "after_positivity": after_pr, "after": after}
    return BalanceResult(keep=after, masks=masks, beta_bin=beta_bin, phi_bin=phi_bin, beta_edges_deg=beta_edges,
                         phi_edges_deg=phi_edges, rate_neg=rate_neg, rate_pos=rate_pos, cell_target=cell_target,
                         notes=tuple(notes))


def beta_bin_stats(res: BalanceResult, success: np.ndarray) -> list[BetaBinStats]:
    """Per-beta-bin counts and positives through the steps (records outside the range go uncounted)."""
    n_beta = len(res.beta_edges_deg) - 1
    inside = res.beta_bin >= 0
    counts = {}
    for name, mask in res.masks.items():
        m = mask & inside
        counts[name] = (np.bincount(res.beta_bin[m], minlength=n_beta),
                        np.bincount(res.beta_bin[m & success], minlength=n_beta))
    out = []
    for b in range(n_beta):
        out.append(BetaBinStats(
            beta_lo_deg=float(res.beta_edges_deg[b]), beta_hi_deg=float(res.beta_edges_deg[b + 1]),
            n_before=int(counts["before"][0][b]), n_pos_before=int(counts["before"][1][b]),
            n_after_psi=int(counts["after_psi"][0][b]), n_pos_after_psi=int(counts["after_psi"][1][b]),
            rate_neg=float(res.rate_neg[b]), rate_pos=float(res.rate_pos[b]),
            n_after_positivity=int(counts["after_positivity"][0][b]),
            n_pos_after_positivity=int(counts["after_positivity"][1][b]),
            n_after=int(counts["after"][0][b]), n_pos_after=int(counts["after"][1][b])))
    return out


def cell_counts(res: BalanceResult, mask: np.ndarray) -> np.ndarray:
    """(n_phi, n_beta) int64 record counts of ``mask`` per (phi, beta) cell."""
    n_beta, n_phi = len(res.beta_edges_deg) - 1, len(res.phi_edges_deg) - 1
    m = mask & (res.beta_bin >= 0) & (res.phi_bin >= 0)
    flat = np.bincount(res.phi_bin[m] * n_beta + res.beta_bin[m], minlength=n_phi * n_beta)
    return flat.reshape(n_phi, n_beta)


# ---------------------------------------------------------------- report

def _pr(n_pos: int, n: int) -> str:
    return f"{n_pos / n:.3f}" if n else ""


TABLE_COLUMNS = ("beta_lo_deg", "beta_hi_deg", "n_before", "pr_before", "n_after_psi", "pr_after_psi",
                 "rate_neg", "rate_pos", "n_after_positivity", "pr_after_positivity", "n_after", "pr_after")


def table_rows(bins: list[BetaBinStats]) -> list[list[str]]:
    rows = []
    for s in bins:
        rows.append([f"{s.beta_lo_deg:g}", f"{s.beta_hi_deg:g}", str(s.n_before), _pr(s.n_pos_before, s.n_before),
                     str(s.n_after_psi), _pr(s.n_pos_after_psi, s.n_after_psi), f"{s.rate_neg:.4f}",
                     f"{s.rate_pos:.4f}", str(s.n_after_positivity),
                     _pr(s.n_pos_after_positivity, s.n_after_positivity), str(s.n_after),
                     _pr(s.n_pos_after, s.n_after)])
    return rows


def table_csv(bins: list[BetaBinStats]) -> str:
    return "\n".join([",".join(TABLE_COLUMNS)] + [",".join(r) for r in table_rows(bins)]) + "\n"


def table_markdown(attrs: BalanceAttrs) -> str:
    bins = attrs.beta_bins
    tot = {k: sum(getattr(s, k) for s in bins) for k in ("n_before", "n_pos_before", "n_after", "n_pos_after")}
    lines = [f"# Balanced view `{attrs.view}`, split `{attrs.split}`", "",
             f"- shards: {len(attrs.shard_keys)}",
             f"- records: {attrs.n_records_before} before, {attrs.n_records_after} after",
             f"- overall pr: {_pr(tot['n_pos_before'], tot['n_before']) or '-'} before, "
             f"{_pr(tot['n_pos_after'], tot['n_after']) or '-'} after "
             f"(target {attrs.config.get('target_positivity')})",
             f"- records per (phi, beta) cell: {attrs.cell_target or '-'}"]
    lines += [f"- note: {n}" for n in attrs.notes]
    lines += ["", "| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(bins)]
    return "\n".join(lines) + "\n"


def balance_figure_png(attrs: BalanceAttrs) -> bytes:
    """Counts (bars) and pr (line) over beta, a) before and b) after (like thesis Fig. 3.5)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    bins = attrs.beta_bins
    centres = np.array([(s.beta_lo_deg + s.beta_hi_deg) / 2 for s in bins])
    widths = np.array([s.beta_hi_deg - s.beta_lo_deg for s in bins])
    fig = Figure(figsize=(10, 4), dpi=100)
    for k, (label, n_key, p_key) in enumerate((("a) before", "n_before", "n_pos_before"),
                                               ("b) after", "n_after", "n_pos_after"))):
        ax = fig.add_subplot(1, 2, k + 1)
        n = np.array([getattr(s, n_key) for s in bins], dtype=float)
        pos = np.array([getattr(s, p_key) for s in bins], dtype=float)
        ax.bar(centres, n, width=widths * 0.9, color="#9ecae1", label="grasps")
        ax.set_xlabel("β [deg]")
        ax.set_ylabel("number of grasps")
        ax.set_title(f"{label} ({int(n.sum())} grasps)")
        ax2 = ax.twinx()
        pr = np.divide(pos, n, out=np.full_like(n, np.nan), where=n > 0)
        ax2.plot(centres, pr, "o-", color="#d62728", markersize=3, label="pr")
        ax2.axhline(float(attrs.config.get("target_positivity", 0.19)), color="#d62728", lw=0.8, ls="--")
        ax2.set_ylim(0.0, 1.0)
        ax2.set_ylabel("positivity rate pr")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


# ---------------------------------------------------------------- stage

def list_units(config: HomegraspConfig) -> list[str]:
    return [f"{config.balance.name}.{split}" for split in config.run.splits()]


def _split_shards(ctx: UnitContext, split: str) -> list[str]:
    keys = []
    for key in ctx.inputs.keys(SCENES_STAGE):
        scenes = read_group(ctx.inputs.unit_dir(SCENES_STAGE, key)).attrs.get("scenes", [])
        splits = {s["split"] for s in scenes}
        if len(splits) > 1:
            raise UnitRejected(f"shard {key} mixes splits {sorted(splits)}")
        if splits == {split}:
            keys.append(key)
    return keys


def read_split_records(ctx: UnitContext, shard_keys: list[str]) -> dict[str, np.ndarray]:
    """Whole columns of every shard of the split, concatenated: shard, image_row, grasp_row, beta, psi, success, phi."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in
                                          ("shard", "image_row", "grasp_row", "beta", "psi", "success", "phi")}
    for s, key in enumerate(shard_keys):
        group = read_group(ctx.inputs.unit_dir(SCENES_STAGE, key))
        cols = read_arrays(group, ["images/T_world_cam", "images/grasp_offsets", "grasps/beta", "grasps/psi",
                                   "grasps/success"])
        offsets = cols["images/grasp_offsets"].astype(np.int64)
        n_grasps = len(cols["grasps/beta"])
        if len(offsets) == 0 or offsets[0] != 0 or offsets[-1] != n_grasps or np.any(np.diff(offsets) < 0):
            raise UnitRejected(f"shard {key}: images/grasp_offsets do not index the {n_grasps} grasp rows")
        image_row = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
        phi_img = camera_inclination(cols["images/T_world_cam"])
        parts["shard"].append(np.full(n_grasps, s, dtype=np.int32))
        parts["image_row"].append(image_row.astype(np.int64))
        parts["grasp_row"].append(np.arange(n_grasps, dtype=np.int64))
        # angles stay float32 as stored: a thesis-sized split holds ~50 M records
        parts["beta"].append(cols["grasps/beta"].astype(np.float32))
        parts["psi"].append(cols["grasps/psi"].astype(np.float32))
        parts["success"].append(cols["grasps/success"].astype(bool))
        parts["phi"].append(phi_img.astype(np.float32)[image_row])
    empty = {"shard": np.int32, "image_row": np.int64, "grasp_row": np.int64, "beta": np.float32,
             "psi": np.float32, "success": bool, "phi": np.float32}
    return {k: (np.concatenate(v) if v else np.zeros(0, dtype=empty[k])) for k, v in parts.items()}


def run_unit(ctx: UnitContext) -> None:
    cfg = ctx.config.balance
    name, _, split = ctx.key.rpartition(".")
    if name != cfg.name or split not in ctx.config.run.splits():
        raise UnitRejected(f"unit key {ctx.key!r} is not '<balance.name>.<split>' for view {cfg.name!r}")
    shard_keys = _split_shards(ctx, split)
    if not shard_keys:
        raise UnitRejected(f"no committed {SCENES_STAGE} shard of split {split!r}")
    rec = read_split_records(ctx, shard_keys)
    res = balance_records(rec["beta"], rec["psi"], rec["success"], rec["phi"], cfg, ctx.rng)
    bins = beta_bin_stats(res, rec["success"])
    attrs = BalanceAttrs(
        schema_version=BALANCE_SCHEMA_VERSION, view=cfg.name, split=split, shard_keys=shard_keys,
        config=cfg.model_dump(mode="json"), n_records_before=int(len(res.keep)),
        n_records_after=int(res.keep.sum()), beta_bins=bins,
        phi_edges_deg=[float(x) for x in res.phi_edges_deg], beta_edges_deg=[float(x) for x in res.beta_edges_deg],
        cells_before=cell_counts(res, res.masks["after_psi"]).tolist(),
        cells_after=cell_counts(res, res.keep).tolist(), cell_target=res.cell_target, notes=list(res.notes))
    sel = np.flatnonzero(res.keep)
    write_selection(ctx.out_dir, rec["shard"][sel], rec["image_row"][sel], rec["grasp_row"][sel], attrs,
                    zstd_level=ctx.config.store.zstd_level)
    write_report(ctx.out_dir, table_csv(bins), table_markdown(attrs), balance_figure_png(attrs))
    ctx.count("records_before", len(res.keep))
    ctx.count("records_after", len(sel))


def _committed_shard(unit_dir: Path, skey: str, ctx: object) -> tuple[str, bool]:
    """(where the shard ``skey`` a selection names is read, whether it is committed). In a root
    (``ctx.store``, local or object store) by its done record, read where it is (only its
    offsets are read); a selection outside a root by the local layout."""
    store = getattr(ctx, "store", None)
    if store is None:
        sdir = unit_dir.parent.parent / SCENES_STAGE / skey
        return str(sdir), sdir.is_dir()
    if skey not in (ctx.committed(SCENES_STAGE) or set()):  # type: ignore[attr-defined]
        return store.location(f"{SCENES_STAGE}/{skey}"), False
    return store.unit_url(SCENES_STAGE, skey), True


def check_selection(unit_dir: Path, data: dict[str, np.ndarray], ctx: object = None) -> list[tuple[str, object, str]]:
    """Unit check (``Stage.checks``; the layout itself is validated by the generic checker): the
    report files exist, the selection is sorted without duplicates and points at existing grasp
    rows of the named shards (image rows consistent with their offsets)."""
    unit_dir = Path(unit_dir)
    out = [(str(unit_dir / f), None, "missing report file") for f in REPORT_FILES if not (unit_dir / f).is_file()]
    if any(k not in data for k in ("shard", "grasp_row", "image_row")):
        return out  # the layout violation is reported by the generic checker
    try:
        cols, attrs = read_selection(unit_dir)
    except Exception as exc:  # the generic checker names the bad attribute; this says what is left unchecked
        return [*out, (str(unit_dir), None, f"selection unreadable ({type(exc).__name__}); selection invariants "
                                            "not checked")]
    sel_path = str(unit_dir)
    shard, grow, irow = cols["shard"].astype(np.int64), cols["grasp_row"], cols["image_row"]
    if len(grow) != attrs.n_records_after:
        out.append((sel_path, None, f"{len(grow)} rows but attrs.n_records_after = {attrs.n_records_after}"))
    key = shard * (int(grow.max(initial=0)) + 1) + grow
    if np.any(np.diff(key) <= 0):
        out.append((sel_path, int(np.argmax(np.diff(key) <= 0)), "rows not sorted by (shard, grasp_row) or duplicated"))
    if np.any(shard >= len(attrs.shard_keys)):
        out.append((f"{sel_path}/shard", int(np.argmax(shard >= len(attrs.shard_keys))), "shard index out of range"))
        return out
    for s, skey in enumerate(attrs.shard_keys):
        sdir, committed = _committed_shard(unit_dir, skey, ctx)
        if not committed:
            out.append((sdir, None, f"selection names shard {skey}, which does not exist"))
            continue
        offsets = np.asarray(read_group(sdir)["images/grasp_offsets"][...], dtype=np.int64)
        m = shard == s
        g, im = grow[m], irow[m]
        bad = (g >= offsets[-1]) | (im >= len(offsets) - 1)
        if bad.any():
            out.append((f"{sel_path}/grasp_row", int(np.flatnonzero(m)[np.argmax(bad)]), f"row beyond shard {skey}"))
            continue
        wrong = (offsets[im] > g) | (g >= offsets[im + 1])
        if wrong.any():
            out.append((f"{sel_path}/image_row", int(np.flatnonzero(m)[np.argmax(wrong)]),
                        f"image_row does not hold grasp_row in shard {skey}"))
    return out


STAGE = Stage(
    name="dataset.balance",
    inputs=(SCENES_STAGE,),
    config_sections=("balance",),
    version="2",
    list_units=list_units,
    run_unit=run_unit,
    layouts=(UnitLayout("", SELECTION_LAYOUT),),
    checks=(check_selection,),
    description="Selection index balancing pr over beta and counts over (phi, beta) (thesis §3.3.2).",
)
