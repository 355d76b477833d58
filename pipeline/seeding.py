"""Seed derivation: every unit's generator comes from (master seed, stage, unit key).

The derivation is a stable hash (sha256), never Python's randomised ``hash()``,
so any unit can be reproduced alone and a retry is bit-identical.
"""

from __future__ import annotations

import hashlib

import numpy as np


def _words(text: str) -> list[int]:
    digest = hashlib.sha256(text.encode("utf-8")).digest()
    return [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]


def unit_entropy(master_seed: int, stage: str, key: str) -> tuple[int, ...]:
    """SeedSequence entropy words for one unit."""
    if master_seed < 0:
        raise ValueError("master seed must be >= 0")
    lo, hi = master_seed & 0xFFFFFFFF, master_seed >> 32
    return (lo, hi, *_words(stage), *_words(key))


def derive_entropy(parent: tuple[int, ...], *words: int | str) -> tuple[int, ...]:
    extra: list[int] = []
    for w in words:
        extra.extend(_words(w) if isinstance(w, str) else [int(w) & 0xFFFFFFFF])
    return (*parent, *extra)


def unit_rng(master_seed: int, stage: str, key: str) -> tuple[np.random.Generator, tuple[int, ...]]:
    entropy = unit_entropy(master_seed, stage, key)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy))), entropy


def child_rng(parent: tuple[int, ...], *words: int | str) -> np.random.Generator:
    """The generator of a sub-part (``words``) of the unit whose entropy is ``parent``
    (``UnitContext.child_rng``; also what the driver's estimate of a unit re-draws)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(derive_entropy(parent, *words))))
