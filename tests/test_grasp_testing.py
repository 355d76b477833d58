"""Grasp testing (Algorithm 5.2) with real pybullet and python-fcl: outcomes, both designs, runs."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/ helpers

from bench.grasp_scenes import box_furniture
from homegrasp.schemas.config import SPLITS, load_config
from homegrasp.schemas.config.grasp_test import GraspTestConfig
from homegrasp.schemas.gripper import GRIPPER_PRESETS
from homegrasp.schemas.outcomes import Outcome
from homegrasp.stages.scenes.grasp_prefilter import collides_with
from homegrasp.stages.scenes.grasp_testing import GraspTester, circular_success_runs, orientation_poses
from homegrasp.stages.scenes.scene_simulation import instance_grasps, split_inputs
from homegrasp.stages.sim.scene_model import PlacedObject, SettledScene

from scenes_fixtures import cube_object, table

PAL = GRIPPER_PRESETS["pal"]
TOP_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # x = world x, z = world -z


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


# A small real dataset (objects.prepare, objects.grasps with eps_FC, furniture.annotate),
# built once for this module by the engine: the first 5 household objects and blocks, the
# pybullet duck (an asymmetric mesh of V-HACD pieces), one procedural table and one shelf.
STAGE_OVERRIDES = {"objects": {"sets": ["procedural-household", "blocks"], "max_per_set": 5,
                               "coacd_refine": []},  # the duck keeps its V-HACD pieces
                   "grasps": {"target_count": 20, "max_attempts": 400},
                   "furniture": {"n_tables": 1, "n_shelves": 1}}
DUCK_SET = ("name: test-duck\nsource: {kind: pybullet_data, files: {duck: duck_vhacd.urdf}}\n"
            "mass: {rule: density, density: 400.0}\nsplit: {rule: hash, fractions: [1.0, 0.0, 0.0]}\n")
DUCK = "test-duck--duck"


@pytest.fixture(scope="module")
def stage_data(tmp_path_factory):
    from bench.grasp_scenes import build_dataset, open_dataset

    from stage_runs import committed_inputs

    base = tmp_path_factory.mktemp("grasp_stage_data")
    root = base / "root"
    (base / "duck.yaml").write_text(DUCK_SET)
    overrides = STAGE_OVERRIDES | {"objects": STAGE_OVERRIDES["objects"]
                                   | {"sets": [*STAGE_OVERRIDES["objects"]["sets"], str(base / "duck.yaml")]}}
    config = load_config("default", overrides=overrides)
    build_dataset(root, config, workers=2)
    inputs = committed_inputs(root, config, "scenes.simulate")
    objects = {}  # object id -> (CandidateObject, GraspTable), every split
    for split in SPLITS:
        si = split_inputs(inputs, split)
        objects.update({c.object_id: (c, si.grasps(c.object_id)) for c in si.objects})
    return {"config": config, "train": open_dataset(root, config, "train"), "objects": objects}


def _placed(tmp: Path, name: str, edge: float, xyz) -> PlacedObject:
    cand = cube_object(tmp, name, edge)
    T = np.eye(4)
    T[:3, 3] = xyz
    return PlacedObject(instance=0, object_id=name, urdf_path=cand.urdf_path, scale=1.0, T_world_obj=T,
                        hulls=cand.hulls, mass_kg=cand.mass_kg)


def _grasp(R: np.ndarray, xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = xyz
    return T[None]


def _cube_scene(tmp: Path, edge: float) -> SettledScene:
    obj = _placed(tmp, f"cube{int(edge * 1000)}", edge, (0.0, 0.0, 0.7 + edge / 2))
    return SettledScene(scene_id="cube", furniture=table(tmp), objects=(obj,))


@pytest.mark.parametrize("reference", [False, True])
def test_top_grasp_of_a_5cm_cube_succeeds(tmp_path, reference):
    scene = _cube_scene(tmp_path, 0.05)
    with GraspTester(scene, PAL, GraspTestConfig(reference_mode=reference)) as tester:
        result = tester.test(0, _grasp(TOP_DOWN, (0.0, 0.0, 0.725)), np.array([0.05]), _rng())
    out = result.outcomes[0]
    assert out.dtype == np.uint8 and out.shape == (12,)
    assert out[0] == Outcome.SUCCESS
    # ω = 180° approaches from below the table top: the fingers sit inside the table.
    assert out[6] == Outcome.POSE_COLLIDES
    assert result.counters["physics_trials"] >= 1


def test_10cm_cube_is_wider_than_the_gripper(tmp_path):
    scene = _cube_scene(tmp_path, 0.10)
    with GraspTester(scene, PAL, GraspTestConfig()) as tester:
        T = _grasp(TOP_DOWN, (0.0, 0.0, 0.75))
        wide = tester.test(0, T, np.array([0.10]), _rng())
        # Claiming a narrower width does not help: the open fingers sit inside the cube.
        lying = tester.test(0, T, np.array([0.079]), _rng())
    assert np.all(wide.outcomes == Outcome.TOO_WIDE)
    assert wide.counters["physics_trials"] == 0
    assert not np.any(lying.outcomes == Outcome.SUCCESS)
    assert lying.outcomes[0, 0] == Outcome.POSE_COLLIDES


def _shelf(tmp: Path):
    """A low compartment: bottom board top at z = 0.32, 0.16 m clear height, sides and back."""
    sizes = np.array([[0.6, 0.35, 0.02], [0.6, 0.35, 0.02], [0.02, 0.35, 0.50], [0.02, 0.35, 0.50],
                      [0.6, 0.02, 0.50]])
    centers = np.array([[0.0, 0.0, 0.31], [0.0, 0.0, 0.49], [-0.31, 0.0, 0.25], [0.31, 0.0, 0.25],
                        [0.0, 0.185, 0.25]])
    return box_furniture(tmp / "low_shelf", "low_shelf", sizes, centers)


@pytest.mark.parametrize("reference", [False, True])
def test_top_grasp_inside_a_low_compartment_collides(tmp_path, reference):
    obj = _placed(tmp_path, "cube50", 0.05, (0.0, 0.0, 0.32 + 0.025))
    scene = SettledScene(scene_id="shelf", furniture=_shelf(tmp_path), objects=(obj,))
    with GraspTester(scene, PAL, GraspTestConfig(reference_mode=reference)) as tester:
        result = tester.test(0, _grasp(TOP_DOWN, (0.0, 0.0, 0.345)), np.array([0.05]), _rng())
    assert result.outcomes[0, 0] in (Outcome.POSE_COLLIDES, Outcome.APPROACH_COLLIDES)
    # The same grasp without the upper board is free (see the table test): the board made it collide.
    assert result.counters["too_wide"] == 0


def test_circular_success_runs():
    S, F = Outcome.SUCCESS, Outcome.FAILED_TO_GRASP
    row = np.full(12, F, dtype=np.uint8)
    row[[11, 0, 1]] = S
    assert circular_success_runs(row) == [(0, 0)]
    row = np.full(12, F, dtype=np.uint8)
    row[[2, 3, 4]] = S
    row[[8, 9]] = S
    assert circular_success_runs(row) == [(0, 3), (1, 8)]
    assert circular_success_runs(np.full(12, F, dtype=np.uint8)) == []
    assert circular_success_runs(np.full(12, S, dtype=np.uint8)) == [(0, 5)]
    row = np.full(12, Outcome.POSE_COLLIDES, dtype=np.uint8)
    row[5] = S
    assert circular_success_runs(row) == [(0, 5)]


def _small_scene(tmp: Path) -> SettledScene:
    """Three blocks on the table, two of them side by side 7 cm apart (clutter)."""
    objs = []
    for inst, (name, edge, x) in enumerate((("a", 0.05, -0.035), ("b", 0.05, 0.035), ("c", 0.04, 0.2))):
        p = _placed(tmp, name, edge, (x, 0.05 * inst, 0.7 + edge / 2))
        objs.append(PlacedObject(instance=inst, object_id=p.object_id, urdf_path=p.urdf_path, scale=1.0,
                                 T_world_obj=p.T_world_obj, hulls=p.hulls, mass_kg=p.mass_kg))
    return SettledScene(scene_id="small", furniture=table(tmp), objects=tuple(objs))


@pytest.mark.slow
def test_fast_design_agrees_with_reference_mode(tmp_path):
    import trimesh

    from homegrasp.stages.objects.grasp_sampling import grasp_table

    scene = _small_scene(tmp_path)
    config = load_config("tiny")
    rng = _rng(3)
    grasps = {}
    for obj in scene.objects:  # the real eps_FC sampler on each cube, 3 grasps drawn like the scene stage
        edge = float(np.ptp(obj.hulls[0][:, 0]))
        rows = grasp_table(obj.object_id, trimesh.creation.box((edge, edge, edge)), list(obj.hulls), config, rng)
        drawn = instance_grasps(rows, obj, 3, rng)
        grasps[obj.instance] = (drawn.T_world_tcp, drawn.width)
    out = {}
    for reference in (False, True):
        with GraspTester(scene, PAL, GraspTestConfig(reference_mode=reference)) as tester:
            out[reference] = np.concatenate([tester.test(i, T, w, rng).outcomes for i, (T, w) in grasps.items()])
            assert tester.saved_states == 1
    fast, ref = out[False], out[True]
    assert fast.shape == ref.shape == (9, 12)
    assert (ref == Outcome.SUCCESS).any(), "the scene must contain successful grasps to compare"
    assert (ref != Outcome.SUCCESS).any()
    assert (fast == ref).mean() >= 0.95
    assert ((fast == Outcome.SUCCESS).any(1) == (ref == Outcome.SUCCESS).any(1)).mean() >= 8 / 9


def test_trials_restore_the_world_and_free_saved_states(tmp_path):
    scene = _small_scene(tmp_path)
    with GraspTester(scene, PAL, GraspTestConfig()) as tester:
        assert tester.saved_states == 1
        main_world = tester.world
        runs = [tester.test(0, _grasp(TOP_DOWN, (-0.035, 0.0, 0.725)), np.array([0.05]), _rng()) for _ in range(3)]
        assert tester.saved_states == 1  # only the trials' start state, however many trials ran
        assert tester.world is main_world  # the per-target world with static neighbours is gone again
        assert all(np.array_equal(r.outcomes, runs[0].outcomes) for r in runs)  # every trial starts alike
        assert runs[0].counters["physics_trials"] > 0 and runs[0].counters.get("worlds_built") == 1
        friction = tester.world.friction(tester.gripper.body, 0)[0]
        assert friction == pytest.approx(1.0)
    assert main_world.saved_state_count == 0
    assert not main_world.is_open


def test_prefilter_separates_pose_approach_and_free_poses(tmp_path):
    from homegrasp.stages.scenes.grasp_prefilter import UNDECIDED, prefilter_models, prefilter_outcomes, scene_obstacles

    # One board overhead, z in [0.50, 0.52]; the gripper points down (approach -z world),
    # so its palm top sits 0.16 m above the TCP and the pre-grasp pose is 0.05 m higher.
    board = box_furniture(tmp_path / "board", "board", np.array([[1.0, 1.0, 0.02]]), np.array([[0.0, 0.0, 0.51]]))
    scene = SettledScene(scene_id="board", furniture=board, objects=())
    cfg = GraspTestConfig()
    models = prefilter_models(PAL, cfg.pregrasp_distance_m, cfg.contact_tolerance_m)
    T = np.concatenate([_grasp(TOP_DOWN, (0.0, 0.0, z)) for z in (0.36, 0.32, 0.25)])
    codes = prefilter_outcomes(models, T, scene_obstacles(scene), target=0, lift_distance_m=cfg.lift_distance_m)
    assert codes.tolist() == [Outcome.POSE_COLLIDES, Outcome.APPROACH_COLLIDES, UNDECIDED]
    # A horizontal approach (z = world x, y = world up) under the board: pose and approach are
    # free (palm top at 0.49 m), lifting 0.05 m raises the palm into the board.
    side = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    lift = prefilter_outcomes(models, _grasp(side, (0.0, 0.0, 0.46)), scene_obstacles(scene), target=0,
                              lift_distance_m=cfg.lift_distance_m)
    assert lift.tolist() == [Outcome.RETREAT_COLLIDES]


@pytest.mark.slow
def test_prefilter_pose_check_equals_pybullet_contacts(tmp_path, stage_data):
    """The fcl pose test must decide exactly what pybullet's contacts decide (mesh objects, boxes, floor)."""
    import dataclasses

    from homegrasp.stages.scenes.grasp_prefilter import collides_with

    objs = []
    for inst, (object_id, xy) in enumerate((("procedural-household--001-can", (-0.06, 0.0)),
                                            ("procedural-household--004-mug", (0.07, 0.02)),
                                            ("blocks--cuboid-080x050x030", (0.0, 0.12)))):
        cand, rows = stage_data["objects"][object_id]
        T = np.eye(4)
        T[:2, 3] = xy
        T[2, 3] = 0.7 - min(h[:, 2].min() for h in cand.hulls)
        objs.append((PlacedObject(instance=inst, object_id=cand.object_id, urdf_path=cand.urdf_path, scale=1.0,
                                  T_world_obj=T, hulls=cand.hulls, mass_kg=cand.mass_kg), rows))
    scene = SettledScene(scene_id="exact", furniture=table(tmp_path), objects=tuple(o for o, _ in objs))
    rng = _rng(5)
    with GraspTester(scene, PAL, GraspTestConfig()) as tester:
        poses = []
        for obj, grasp_rows in objs:  # the object's sampled grasps at the pose pybullet reports
            at_rest = dataclasses.replace(obj, T_world_obj=tester.T_world_obj[obj.instance])
            drawn = instance_grasps(grasp_rows, at_rest, 4, rng)
            poses.append(orientation_poses(drawn.T_world_tcp, 12).reshape(-1, 4, 4))
        P = np.concatenate(poses)
        fcl_hit = collides_with(tester.models, "pose", P, tester.obstacles)
        physics_hit = np.zeros(len(P), dtype=bool)
        for k, T in enumerate(P):
            tester.world.restore_state(tester.trial_world.start_state)
            tester.gripper.teleport(T)
            tester.world.calls.detect_collisions()
            physics_hit[k] = bool(tester.trial_world.penetrated_by(tester.gripper.body))
    assert 0 < physics_hit.sum() < len(P)  # both kinds occur
    assert np.array_equal(fcl_hit, physics_hit), np.flatnonzero(fcl_hit != physics_hit)


@pytest.mark.slow
def test_bench_scenes_come_from_the_stages(stage_data):
    """bench.grasp_scenes: scenes on committed furniture units with the objects' sampled grasps."""
    from bench.grasp_scenes import build_scene

    data = stage_data["train"]
    assert set(data.by_category) == {"table", "shelf"}
    for index, category in enumerate(("table", "shelf")):
        bs = build_scene(data, index, category, _rng(11 + index), n_objects=3.0, grasps_per_object=4)
        again = build_scene(data, index, category, _rng(11 + index), n_objects=3.0, grasps_per_object=4)
        assert bs.category == category and bs.furniture_key.startswith(category)
        assert bs.scene.objects, "the drop kept no object"
        assert [o.object_id for o in again.scene.objects] == [o.object_id for o in bs.scene.objects]
        for obj in bs.scene.objects:
            T_world_tcp, width = bs.grasps[obj.instance]
            rows = data.inputs.grasps(obj.object_id)
            pick = bs.picks[obj.instance]
            assert len(pick) == min(4, len(rows)) and np.all(np.diff(pick) > 0)  # without replacement
            T_obj_tcp = rows.T_obj_tcp[pick].copy()
            T_obj_tcp[:, :3, 3] *= obj.scale
            np.testing.assert_allclose(T_world_tcp, obj.T_world_obj @ T_obj_tcp)
            np.testing.assert_allclose(width, rows.width[pick] * obj.scale)
            np.testing.assert_array_equal(again.picks[obj.instance], pick)
            np.testing.assert_array_equal(again.grasps[obj.instance][0], T_world_tcp)  # deterministic



def _flat_box(tmp: Path, size, xyz) -> PlacedObject:
    from scenes_fixtures import box_urdf, box_vertices

    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / "flat.urdf"
    path.write_text(box_urdf("flat", size, 0.1))
    T = np.eye(4)
    T[:3, 3] = xyz
    return PlacedObject(instance=0, object_id="flat", urdf_path=path, scale=1.0, T_world_obj=T,
                        hulls=(box_vertices(size),), mass_kg=0.1)


# A horizontal approach along world +x, closing along world y, gripper y = world up, TCP at
# z = 0.345: the pads (x -0.10..0.01, z 0.32-0.37) rest on the lower board (touching, not
# penetrating: pybullet reports box-box contacts only from distance 0); the palm
# (x -0.16..-0.12, z 0.315-0.375) is in front of the lower board's front edge (x = -0.11).
SIDE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
LOWER_BOARD = ([0.30, 0.35, 0.02], [0.04, 0.0, 0.31])  # size, centre: top z = 0.32, x from -0.11
BOARDS_ABOVE = {  # one furniture body with the lower board; bottom z = 0.40
    "palm": ([0.14, 0.35, 0.02], [-0.18, 0.0, 0.41]),  # x -0.25..-0.11: above the palm only
    "pads": ([0.14, 0.35, 0.02], [-0.04, 0.0, 0.41]),  # x -0.11..0.03: above the pads only
}


@pytest.mark.parametrize("reference", [False, True])
@pytest.mark.parametrize("above", sorted(BOARDS_ABOVE))
def test_lifting_into_the_board_above_is_a_retreat_collision(tmp_path, reference, above):
    """Issue 9 item 7: a pad resting on the lower board excuses neither the palm hitting the
    board above (the same furniture body) during the lift, nor that pad hitting it once it
    has left the lower board."""
    # A flat box (top z = 0.34, 0.39 after the lift) between the pads: it never reaches the
    # board above, the palm (top 0.375) and the pads (top 0.37) do during the 5 cm lift.
    obj = _flat_box(tmp_path, (0.05, 0.05, 0.02), (-0.02, 0.0, 0.33))
    T = _grasp(SIDE, (0.0, 0.0, 0.345))
    cfg = GraspTestConfig(reference_mode=reference)
    sizes, centers = zip(LOWER_BOARD, BOARDS_ABOVE[above])
    shelf = box_furniture(tmp_path / above, f"shelf_{above}", np.array(sizes), np.array(centers))
    with GraspTester(SettledScene(scene_id=above, furniture=shelf, objects=(obj,)), PAL, cfg) as tester:
        result = tester.test(0, T, np.array([0.05]), _rng())
        w = tester.world
        w.restore_state(tester.trial_world.start_state)
        tester.gripper.teleport(T[0])
        w.calls.detect_collisions()
        pads = tester.trial_world.pad_contacts()  # the pads do touch the lower board
        assert (0, tester.furniture) in pads and (1, tester.furniture) in pads
        assert not tester.trial_world.penetrated_by(tester.gripper.body)
    assert result.outcomes[0, 0] == Outcome.RETREAT_COLLIDES
    if reference:  # the lift would otherwise succeed: only the board above made it collide
        low = box_furniture(tmp_path / "low_only", "low_only", np.array([sizes[0]]), np.array([centers[0]]))
        with GraspTester(SettledScene(scene_id="low", furniture=low, objects=(obj,)), PAL, cfg) as tester:
            assert tester.test(0, T, np.array([0.05]), _rng()).outcomes[0, 0] == Outcome.SUCCESS


def _resting_pose(cand, furniture, xy, yaw: float, scale: float = 1.0) -> np.ndarray:
    """Where ``cand`` (hulls already times ``scale``) comes to rest when released just above
    the table top at ``xy`` (real pybullet, 1 s): (4, 4) T_world_obj."""
    from homegrasp.stages.sim.physics import PhysicsWorld

    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:2, 3] = xy
    T[2, 3] = 0.702 - min((h @ T[:3, :3].T)[:, 2].min() for h in cand.hulls)
    with PhysicsWorld() as w:
        w.load_floor()
        w.load_urdf(furniture.urdf_path, fixed=True)
        body = w.load_object(cand.urdf_path, T, scale)
        w.step(w.steps_for(1.0))
        return w.pose(body)


@pytest.mark.slow
def test_a_trial_does_not_depend_on_the_trials_before_it(tmp_path, stage_data):
    """A restored trial of a compound mesh (the duck's V-HACD pieces, next to a multi-part mug)
    ends where it ends whatever ran before it (within 10 µm): without sorted contact pairs it did
    not (the broadphase's pair order depends on history), and marginal grips changed labels."""
    import dataclasses

    furniture = table(tmp_path)
    objs = []
    for inst, (object_id, xy, yaw, s) in enumerate(((DUCK, (0.0, 0.0), 0.3, 0.7),  # 5.8 cm long: fits the jaws
                                                    ("procedural-household--004-mug", (0.08, 0.03), 1.0, 1.0))):
        cand, _ = stage_data["objects"][object_id]
        cand = dataclasses.replace(cand, hulls=tuple(h * s for h in cand.hulls))
        objs.append(PlacedObject(instance=inst, object_id=object_id, urdf_path=cand.urdf_path, scale=s,
                                 T_world_obj=_resting_pose(cand, furniture, xy, yaw, s), hulls=cand.hulls,
                                 mass_kg=cand.mass_kg * s**3))
    scene = SettledScene(scene_id="history", furniture=furniture, objects=tuple(objs))
    with GraspTester(scene, PAL, GraspTestConfig(reference_mode=True)) as tester:
        # Top-down grasps through the duck's centre of mass, closing axis at 24 yaws.
        com = tester.T_world_obj[0][:3, 3]
        poses = []
        for yaw in np.linspace(0.0, np.pi, 24, endpoint=False):
            R = TOP_DOWN.copy()
            R[:2, 0] = np.cos(yaw), np.sin(yaw)
            R[:2, 1] = np.sin(yaw), -np.cos(yaw)
            poses.append(_grasp(R, com)[0])
        poses = np.array(poses)
        trials = poses[~collides_with(tester.models, "approach", poses, tester.obstacles)]
        assert len(trials) >= 6, "the duck needs top-down grasps whose approach is free"

        def final_pose(T):
            code, _ = tester.trial(0, T)
            return code, tester.world.pose(tester.bodies[0])

        first = [final_pose(T) for T in trials]
        again = [final_pose(T) for T in trials[::-1]][::-1]  # the same trials after other histories
    assert any(code == Outcome.SUCCESS for code, _ in first)
    for (code_a, pose_a), (code_b, pose_b) in zip(first, again):
        assert code_a == code_b
        # Measured: 9 mm apart with the broadphase's own pair order; with sorted pairs 1e-10 m in
        # an earlier install and 2.4e-6 with pybullet 3.2.7, trimesh 5.2.5, coacd 1.0.14. The bound
        # stays ~1000x below the failure it guards against.
        np.testing.assert_allclose(pose_a, pose_b, rtol=0.0, atol=1e-5)


def test_bench_mesh_manifests_list_the_asymmetric_meshes(tmp_path):
    """bench.grasp_scenes.mesh_manifests: duck, teddy, bunny, torus, pybullet mug, the ten
    procedural mugs, and the OCRTOC scans only when ../shared/data holds them."""
    from bench.grasp_scenes import OCRTOC_DIR, mesh_manifests
    from object_sets import resolve_set

    names = lambda paths: sorted(e.id for p in paths for e in resolve_set(p))  # noqa: E731
    without = names(mesh_manifests(tmp_path / "a", ocrtoc_dir=None))
    assert [n for n in without if n.startswith("bench-pybullet--")] == [
        f"bench-pybullet--{n}" for n in ("bunny", "duck", "mug", "teddy", "torus")]
    mugs = [n for n in without if n.startswith("bench-mugs--")]
    assert len(mugs) == 10 and all(n.endswith("-mug") for n in mugs)
    if OCRTOC_DIR.is_dir():
        ocrtoc = [n for n in names(mesh_manifests(tmp_path / "b")) if n.startswith("bench-ocrtoc--")]
        assert len(ocrtoc) == len(list(OCRTOC_DIR.glob("*/model.urdf"))) > 0
        assert "bench-ocrtoc--power_drill" in ocrtoc
