"""``trial_loop.nearest_instance`` with its hull meshes built once per scene (``instance_pieces``)
picks the same instance at the same signed distances as building them at every call.

Object: pybullet_data's duck with its own V-HACD pieces (an asymmetric, non-convex union of
convex hulls), two instances at different scales and tilted poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet_data
from scipy.spatial.transform import Rotation

from homegrasp.pipeline.io.meshes import read_obj_pieces
from homegrasp.schemas.conventions import make_transform
from homegrasp.stages.evaluation.trial_loop import instance_pieces, nearest_instance
from homegrasp.stages.scenes.label_consistency import hull_signed_distance
from homegrasp.stages.sim.scene_model import PlacedObject

DUCK = Path(pybullet_data.getDataPath()) / "duck_vhacd.obj"


def _ducks() -> dict[int, PlacedObject]:
    pieces = read_obj_pieces(DUCK)
    assert pieces is not None and len(pieces) > 2
    centre = np.concatenate(pieces).mean(axis=0)
    out = {}
    for inst, (scale, euler, xyz) in enumerate([(0.035, (20, -35, 70), (0.0, 0.0, 0.8)),
                                                (0.028, (-60, 10, 200), (0.09, 0.03, 0.82))]):
        T = make_transform(Rotation.from_euler("xyz", euler, degrees=True).as_matrix(), np.array(xyz))
        out[inst] = PlacedObject(instance=inst, object_id="duck", urdf_path=DUCK, scale=scale, T_world_obj=T,
                                 hulls=tuple((p - centre) * scale for p in pieces), mass_kg=0.1)
    return out


def test_prebuilt_pieces_pick_the_same_instance_as_per_call_hulls():
    objects = _ducks()
    pieces = instance_pieces(objects)
    rng = np.random.default_rng(21)
    # points around and between the two ducks, some inside them
    points = rng.uniform([-0.06, -0.06, 0.74], [0.15, 0.09, 0.88], size=(60, 3))
    points[:10] = [o.T_world_obj[:3, 3] for o in objects.values()] * 5  # at the frames' origins (inside)
    picked = [nearest_instance(objects, p) for p in points]
    assert picked == [nearest_instance(objects, p, pieces) for p in points]
    assert set(picked) == {0, 1}
    # the distances themselves are bit-identical, not only the choice
    for i, o in objects.items():
        p_obj = (points - o.T_world_obj[:3, 3]) @ o.T_world_obj[:3, :3]
        assert np.array_equal(hull_signed_distance(list(o.hulls), p_obj), hull_signed_distance(pieces[i], p_obj))
    assert picked[0] == 0 and picked[1] == 1  # inside an instance picks it
