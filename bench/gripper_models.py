"""The gripper models from robot descriptions next to the box presets (figures in mm).

    .venv/bin/python bench/gripper_models.py [--grippers ../shared/data/grippers]

Prints JSON: for ``pal-urdf`` vs the ``pal`` box preset the opening range, pad and palm
extents in the TCP frame and their differences; for ``robotiq-2f85`` the opening range,
the driving joint per opening, the TCP's depth offset (how far the TCP moves along the
approach axis as the hand closes) and the contact patch sizes; plus the load times.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from homegrasp.schemas.gripper import GRIPPER_PRESETS, ROBOT_GRIPPER_PRESETS
from homegrasp.stages.sim.gripper_model import GripperModel


def mm(x) -> float | list:
    return np.round(np.asarray(x) * 1e3, 2).tolist()


def extents(v: np.ndarray) -> dict:
    return {"lo_mm": mm(v.min(axis=0)), "hi_mm": mm(v.max(axis=0)), "size_mm": mm(np.ptp(v, axis=0))}


def load(name: str, grippers: Path) -> tuple[GripperModel, float]:
    spec = ROBOT_GRIPPER_PRESETS[name].model_copy(update={"search_path": (str(grippers),)})
    t = time.perf_counter()
    model = GripperModel.from_description(spec)
    return model, time.perf_counter() - t


def pal(grippers: Path) -> dict:
    box = GRIPPER_PRESETS["pal"]
    model, secs = load("pal-urdf", grippers)
    boxes = GripperModel.from_spec(box)
    w = box.max_opening_m
    urdf = dict(zip(model.piece_links, model.pieces(w)))
    ref = dict(zip(("palm", "finger_1", "finger_2"), boxes.pieces(w)))
    out: dict = {"load_s": round(secs, 3), "max_opening_mm": {"urdf": mm(model.mechanical_max_opening_m),
                                                              "box": mm(box.max_opening_m)}}
    pairs = {"pad_1": (model.pad_links[0], "finger_1"), "pad_2": (model.pad_links[1], "finger_2"),
             "palm": ("gripper_link", "palm")}
    for key, (u, b) in pairs.items():
        eu, eb = extents(urdf[u]), extents(ref[b])
        out[key] = {"urdf": eu, "box": eb,
                    "diff_mm": {k: mm(np.subtract(eu[k], eb[k]) / 1e3) for k in ("lo_mm", "hi_mm", "size_mm")}}
    return out


def robotiq(grippers: Path) -> dict:
    model, secs = load("robotiq-2f85", grippers)
    rows = []
    for w in np.linspace(model.max_opening_m, model.min_opening_m, 9):
        bounds, _ = model.contact_patches(w)
        rows.append({"opening_mm": mm(w), "knuckle_rad": round(model.driving_value(w), 4),
                     "tcp_depth_mm": mm(model.tcp_depth_m(w)), "patch_mm": mm(np.ptp(bounds[0], axis=0)[1:])})
    open_pieces = model.pieces()
    return {"load_s": round(secs, 3), "pieces": len(open_pieces), "opening_range_mm": mm([model.min_opening_m,
                                                                                         model.max_opening_m]),
            "open_hand_extent": extents(np.concatenate(open_pieces)), "by_opening": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grippers", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data" / "grippers")
    args = ap.parse_args()
    print(json.dumps({"pal-urdf_vs_pal": pal(args.grippers), "robotiq-2f85": robotiq(args.grippers)}, indent=1))


if __name__ == "__main__":
    main()
