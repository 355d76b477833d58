"""Regenerate the committed annotations of the default procedural furniture set.

    .venv/bin/python -m furniture_annotations.regenerate [--check]

Writes ``furniture_annotations/<id>.json`` for every procedural unit of
``load_config('domestic')`` (50 tables + 50 shelves, master seed 0), exactly what the
``furniture.annotate`` stage writes as ``annotation.json`` for those units. With
``--check`` nothing is written; the exit code is 1 if any file would change.
"""

from __future__ import annotations

import sys
from pathlib import Path

from homegrasp.pipeline.io.furniture import annotation_json
from homegrasp.pipeline.seeding import unit_rng
from homegrasp.schemas.config import HomegraspConfig, load_config
from homegrasp.stages.furniture.furniture_annotation import STAGE_NAME, build_procedural, list_units

HERE = Path(__file__).resolve().parent


def procedural_annotation_texts(config: HomegraspConfig) -> dict[str, str]:
    """{unit id: annotation JSON text} of the config's procedural units, as the stage derives them."""
    out = {}
    for key in list_units(config):
        if key.startswith("ext-"):
            continue
        rng, _ = unit_rng(config.run.seed, STAGE_NAME, key)
        ann, _, _ = build_procedural(key, config.furniture, rng)
        out[key] = annotation_json(ann)
    return out


def main(argv: list[str]) -> int:
    check = "--check" in argv
    texts = procedural_annotation_texts(load_config("domestic"))
    changed = [k for k, t in texts.items() if not (HERE / f"{k}.json").is_file() or (HERE / f"{k}.json").read_text() != t]
    if not check:
        for k in changed:
            (HERE / f"{k}.json").write_text(texts[k])
    print(f"{len(texts)} annotations, {len(changed)} {'differ' if check else 'written'}")
    return 1 if (check and changed) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
