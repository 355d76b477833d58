"""``homegrasp cache info|prune``: the host's caches under ``HOMEGRASP_CACHE``.

- ``units/``: local copies of input units of object-store roots (``pipeline.input_cache``),
  bounded by ``engine.worker_cache_bytes``; ``prune`` evicts the least recently used
  entries no process is using.
- ``coacd/``: convex decompositions by mesh hash (``stages/objects/convex_decomposition``);
  ``prune --coacd-max-bytes`` deletes the oldest first (a deleted one is recomputed when
  needed, at 15-75 CPU-s per mesh).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

import typer

from homegrasp.pipeline.input_cache import InputCache, trim_oldest_files
from homegrasp.pipeline.store import default_cache_dir
from homegrasp.schemas.config.engine import DEFAULT_WORKER_CACHE_BYTES

app = typer.Typer(help="The host's caches (HOMEGRASP_CACHE): local copies of input units, CoACD decompositions.",
                  no_args_is_help=True)

_UNITS = {"": 1, "b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12,
          "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}


def parse_bytes(text: str) -> int:
    """``"4GB"``, ``"500 MiB"``, ``"1200"`` -> bytes (decimal kB/MB/GB, binary KiB/MiB/GiB)."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([a-zA-Z]*)\s*", text)
    if not m or m.group(2).lower() not in _UNITS:
        raise typer.BadParameter(f"{text!r} is not a size (e.g. 4GB, 500MiB, 1200)")
    return int(float(m.group(1)) * _UNITS[m.group(2).lower()])


CacheOpt = Annotated[Path | None, typer.Option("--cache", help="The cache folder (default: HOMEGRASP_CACHE, "
                                                               "else ~/.cache/homegrasp).")]


def _coacd_files(cache: Path) -> list[Path]:
    folder = cache / "coacd"
    return sorted(p for p in folder.glob("*.npz") if p.is_file()) if folder.is_dir() else []


@app.command()
def info(cache: CacheOpt = None) -> None:
    """Entries, bytes and entries in use, per stage; CoACD files and bytes."""
    base = cache or default_cache_dir()
    entries = InputCache(base / "units", DEFAULT_WORKER_CACHE_BYTES).entries()
    typer.echo(f"{base}")
    typer.echo(f"unit copies: {len(entries)} entries, {sum(e.bytes for e in entries):,} bytes "
               f"({sum(e.in_use for e in entries)} in use)")
    for stage in sorted({e.stage for e in entries}):
        mine = [e for e in entries if e.stage == stage]
        typer.echo(f"  {stage}: {len(mine)} entries, {sum(e.bytes for e in mine):,} bytes")
    files = _coacd_files(base)
    typer.echo(f"coacd: {len(files)} files, {sum(p.stat().st_size for p in files):,} bytes")


@app.command()
def prune(
    cache: CacheOpt = None,
    max_bytes: Annotated[str, typer.Option(help="Trim the unit copies to this size (least recently used first; "
                                                "entries in use stay).")] = f"{DEFAULT_WORKER_CACHE_BYTES}",
    coacd_max_bytes: Annotated[str | None, typer.Option(help="Also trim the CoACD cache to this size (oldest "
                                                             "first). Default: leave it.")] = None,
) -> None:
    """Trim the unit copies (and, if asked, the CoACD cache) to a size."""
    base = cache or default_cache_dir()
    limit = parse_bytes(max_bytes)
    units = InputCache(base / "units", limit)
    evicted, freed = units.trim()
    left = sum(e.bytes for e in units.entries())
    typer.echo(f"unit copies: evicted {evicted} entries ({freed:,} bytes); {left:,} bytes left")
    if coacd_max_bytes is not None:
        deleted, freed = trim_oldest_files(_coacd_files(base), parse_bytes(coacd_max_bytes))
        left = sum(p.stat().st_size for p in _coacd_files(base))
        typer.echo(f"coacd: deleted {deleted} files ({freed:,} bytes); {left:,} bytes left")
