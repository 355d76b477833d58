"""The content digest of a unit directory, and its verification against a done record."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from .errors import UnitCorrupt


def digest_dir(path: Path) -> str:
    """sha256 over every file below ``path``: relative posix path, size and content, in the
    order of the paths' components (as ``pathlib`` sorts them: ``a/b`` before ``a-b``)."""
    h = hashlib.sha256()
    base = os.fspath(path)
    files: list[tuple[tuple[str, ...], str]] = []
    for dirpath, _, names in os.walk(base):
        rel_dir = os.path.relpath(dirpath, base)
        parts = () if rel_dir == "." else tuple(rel_dir.split(os.sep))
        for name in names:
            full = os.path.join(dirpath, name)
            if os.path.isfile(full):
                files.append(((*parts, name), full))
    files.sort()
    for parts, full in files:
        with open(full, "rb") as f:
            data = f.read()
        h.update(f"{'/'.join(parts)}\0{len(data)}\0".encode())
        h.update(hashlib.sha256(data).digest())
    return h.hexdigest()


def verify_digest(path: Path, expected: str, shown: str) -> None:
    """Raise ``UnitCorrupt(shown, ...)`` unless the files below ``path`` have the digest
    ``expected`` (a done record's); ``shown`` is where the unit is, for the error."""
    actual = digest_dir(path)
    if actual != expected:
        raise UnitCorrupt(shown, f"digest mismatch: record {expected[:16]}…, data {actual[:16]}…")
