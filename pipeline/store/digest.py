"""The content digest of a unit directory, and its verification against a done record."""

from __future__ import annotations

import hashlib
from pathlib import Path

from .errors import UnitCorrupt


def digest_dir(path: Path) -> str:
    """sha256 over every file below ``path``: relative posix path, size and content, sorted."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file())
    for p in files:
        rel = p.relative_to(path).as_posix()
        data = p.read_bytes()
        h.update(f"{rel}\0{len(data)}\0".encode())
        h.update(hashlib.sha256(data).digest())
    return h.hexdigest()


def verify_digest(path: Path, expected: str, shown: str) -> None:
    """Raise ``UnitCorrupt(shown, ...)`` unless the files below ``path`` have the digest
    ``expected`` (a done record's); ``shown`` is where the unit is, for the error."""
    actual = digest_dir(path)
    if actual != expected:
        raise UnitCorrupt(shown, f"digest mismatch: record {expected[:16]}…, data {actual[:16]}…")
