"""The committed layout description is the one the schemas generate (so it cannot drift)."""

from pathlib import Path

from homegrasp.pipeline.layout_doc import layout_markdown
from homegrasp.registry import REGISTRY

REPO = Path(__file__).resolve().parents[1]


def test_committed_layout_matches_schemas():
    committed = (REPO / "schemas" / "LAYOUT.md").read_text()
    assert committed == layout_markdown(REGISTRY) + "\n", "run `homegrasp layout > schemas/LAYOUT.md` and commit it"


def test_layout_names_every_shard_array():
    from homegrasp.schemas.shard import SHARD_LAYOUT

    text = layout_markdown(REGISTRY)
    for group in SHARD_LAYOUT.subgroups:
        for array in group.arrays:
            assert f"`{array.name}`" in text
