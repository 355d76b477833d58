"""The figures of an evaluation report and its summary lines (``homegrasp evaluate-report``):
GSR, CR, VCR and Γ per proposer with their bootstrap CIs (``METRICS_SIZE_PX``) and the EGAD
7 × 7 grids (``GRID_SIZE_PX``), written next to ``report.write_reports``' JSON and CSV files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from homegrasp.pipeline.io.evaluation import write_bytes
from homegrasp.pipeline.io.figures import figure, png_bytes
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.evaluation import EvalReport

from .report import write_reports

METRICS_SIZE_PX = (1100, 420)
GRID_SIZE_PX = (900, 420)
GRID = 7


# ---------------------------------------------------------------- figures
def metrics_figure(reports: dict[str, EvalReport]) -> bytes:
    """GSR, CR, VCR and Γ with their bootstrap CIs per proposer (left), failure-cause shares (right)."""
    fig = figure(METRICS_SIZE_PX)
    ax, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    names = ("gsr", "cr", "vcr", "fitness")
    width = 0.8 / max(1, len(reports))
    for j, (slug, rep) in enumerate(reports.items()):
        vals, lo, hi = [], [], []
        for n in names:
            e = getattr(rep.overall, n)
            v = e.value if e.value is not None else 0.0
            vals.append(v)
            lo.append(max(0.0, v - (e.ci_low if e.ci_low is not None else v)))
            hi.append(max(0.0, (e.ci_high if e.ci_high is not None else v) - v))
        ax.bar([i + j * width for i in range(len(names))], vals, width, yerr=[lo, hi], capsize=3, label=slug)
    ax.set_xticks([i + 0.4 - width / 2 for i in range(len(names))], ["GSR", "CR", "VCR", "Γ"])
    ax.set_ylim(0, 1.05)
    ax.set_title("metrics (bootstrap CI over scenes)")
    ax.legend(fontsize=8)
    causes = sorted({c for r in reports.values() for c in r.overall.failure_shares})
    for j, (slug, rep) in enumerate(reports.items()):
        ax2.bar([i + j * width for i in range(len(causes))], [rep.overall.failure_shares.get(c, 0.0) for c in causes],
                width, label=slug)
    ax2.set_xticks([i + 0.4 - width / 2 for i in range(len(causes))], causes, rotation=30, ha="right", fontsize=8)
    ax2.set_ylim(0, 1.05)
    ax2.set_title("share of failed attempts by cause")
    fig.subplots_adjust(bottom=0.3)
    return png_bytes(fig)


def grid_figure(rep: EvalReport) -> bytes:
    """EGAD-style 7 × 7 heat maps (shape complexity × grasp-difficulty bin) of GSR and CR."""
    fig = figure(GRID_SIZE_PX)
    for k, name in enumerate(("gsr", "cr")):
        ax = fig.add_subplot(1, 2, k + 1)
        m = np.full((GRID, GRID), np.nan)
        for c in rep.egad_grid:
            v = getattr(c, name)
            m[c.complexity, c.difficulty_bin] = np.nan if v is None else v
        im = ax.imshow(m, origin="lower", vmin=0, vmax=1, cmap="viridis")
        ax.set_xlabel("grasp difficulty bin (easy -> hard)")
        ax.set_ylabel("shape complexity")
        ax.set_title(name.upper())
        fig.colorbar(im, ax=ax, fraction=0.046)
    return png_bytes(fig)


def format_estimate(e) -> str:
    """``value [ci_low, ci_high]`` of a metric estimate, or ``-`` without a value."""
    if e.value is None:
        return "   -  "
    ci = f" [{e.ci_low:.3f}, {e.ci_high:.3f}]" if e.ci_low is not None else ""
    return f"{e.value:.3f}{ci}"


def write_report(root: Path, output: Path, cfg: HomegraspConfig) -> dict[str, EvalReport]:
    """The report of every proposer in ``root`` written to ``output``: JSON and CSV tables
    (``report.write_reports``), ``metrics.png`` and one ``egad_grid.<slug>.png`` per proposer with a grid."""
    reports = write_reports(root, output, cfg)
    if reports:
        write_bytes(output / "metrics.png", metrics_figure(reports))
    for slug, rep in reports.items():
        if rep.egad_grid:
            write_bytes(output / f"egad_grid.{slug}.png", grid_figure(rep))
    return reports


def summary_lines(reports: dict[str, EvalReport]) -> list[str]:
    """A few lines per proposer: overall metrics with CIs, per group, outcome shares, CPU per attempt."""
    lines = []
    for slug, rep in reports.items():
        m = rep.overall
        lines.append(f"{slug} ({rep.setup}, {m.scenes} scenes, {m.objects} objects, {m.attempts} attempts): "
                     f"GSR {format_estimate(m.gsr)}  CR {format_estimate(m.cr)}  VCR {format_estimate(m.vcr)}  "
                     f"Γ {format_estimate(m.fitness)}")
        for g, gm in rep.by_group.items():
            lines.append(f"    {g:10s} {gm.scenes:4d} scenes: GSR {format_estimate(gm.gsr)}  CR {format_estimate(gm.cr)}  "
                         f"VCR {format_estimate(gm.vcr)}  Γ {format_estimate(gm.fitness)}")
        if m.attempt_shares:
            lines.append("    outcomes (share of attempts): "
                         + ", ".join(f"{k} {v:.2f}" for k, v in m.attempt_shares.items()))
        if m.cpu_s_per_attempt is not None:
            lines.append(f"    CPU per attempt: {m.cpu_s_per_attempt:.2f} s (proposer {m.cpu_s_proposer_per_attempt:.2f} s)")
    return lines
