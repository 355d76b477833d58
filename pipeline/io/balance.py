"""Files of a ``dataset.balance`` unit: the selection index and its report (schemas/balance.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from homegrasp.schemas.balance import SELECTION_LAYOUT, BalanceAttrs

from .zarr_groups import read_group, write_group

REPORT_FILES = ("balance.csv", "balance.md", "balance.png")


def write_selection(unit_dir: str | Path, shard: np.ndarray, image_row: np.ndarray, grasp_row: np.ndarray,
                    attrs: BalanceAttrs, zstd_level: int = 3) -> None:
    """Write the selection index (three (n,) integer columns) with its attributes as the Zarr group
    ``unit_dir`` itself (absent or empty; the report files go next to its zarr.json afterwards)."""
    write_group(Path(unit_dir), SELECTION_LAYOUT, {"shard": shard, "image_row": image_row, "grasp_row": grasp_row},
                attrs=attrs.model_dump(mode="json"), zstd_level=zstd_level)


def read_selection(unit_dir: str | Path) -> tuple[dict[str, np.ndarray], BalanceAttrs]:
    """(columns {"shard", "image_row", "grasp_row"}, attributes) of a balanced view unit."""
    group = read_group(str(unit_dir))
    cols = {name: np.asarray(group[name][...]) for name in ("shard", "image_row", "grasp_row")}
    return cols, BalanceAttrs.model_validate(dict(group.attrs))


def write_report(unit_dir: str | Path, csv_text: str, markdown: str, png: bytes) -> None:
    """Write the per-bin table (CSV, Markdown) and the plot (PNG bytes)."""
    unit_dir = Path(unit_dir)
    (unit_dir / "balance.csv").write_text(csv_text)
    (unit_dir / "balance.md").write_text(markdown)
    (unit_dir / "balance.png").write_bytes(png)


def read_report(unit_dir: str | Path) -> tuple[str, str, bytes]:
    unit_dir = Path(unit_dir)
    return ((unit_dir / "balance.csv").read_text(), (unit_dir / "balance.md").read_text(),
            (unit_dir / "balance.png").read_bytes())
