"""What a dataset root holds, by split: the committed ``scenes.simulate`` shards."""

from __future__ import annotations

from pathlib import Path

from homegrasp.pipeline.store import open_store

from .shards import open_shard, read_shard_attrs

SCENES_STAGE = "scenes.simulate"


def committed_shards(root: str | Path) -> dict[str, list[str]]:
    """Committed scenes.simulate unit keys by split (from the shards' scene records), sorted."""
    store = open_store(root)
    out: dict[str, list[str]] = {}
    for key in store.committed_keys(SCENES_STAGE):
        attrs = read_shard_attrs(open_shard(store.unit_url(SCENES_STAGE, key)))
        for split in sorted({s.split for s in attrs.scenes}):
            out.setdefault(split, []).append(key)
    return out
