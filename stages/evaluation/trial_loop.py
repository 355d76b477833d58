"""The trial loop of one evaluation scene (SPEC §10, thesis §5.4.1-§5.4.2).

Per trial: sample a camera pose (tabletop: the sphere about the workspace centre; domestic:
the furniture's camera regions), render depth and segmentation and add the dataset's
Kinect noise (``scenes.render``, ``scenes.noise``), hand the noisy depth (and, for proposers
that declare "grasp guiding", the segmentation) to the proposer, execute its best proposal
with the dataset's grasp tester (``scenes.grasp_test``: same gripper, pre-grasp 0.05 m,
approach, close with at most 5 N, lift 0.05 m, same outcome codes) on the instance nearest
to the proposed TCP, and, if it was lifted, remove it and let the rest settle (an object
that then leaves its workspace is recorded as fallen, not cleared). Stop after
``consecutive_failure_limit`` failures in a row (2 tabletop, 5 domestic), when the proposer
returns nothing, when the scene is cleared, or at the safety bound of
``max_attempts_per_object`` × objects.

A failed trial leaves the scene as it was: the tester runs every trial from the scene's
state in its own world, so a failure does not disturb the other objects (a simplification
against the real robot, where a failed grasp may push objects).

Frames: world z up (m); views ``T_world_cam`` (OpenCV); proposals ``T_cam_grasp``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.conventions import invert_transform
from homegrasp.schemas.evaluation import Attempt, EvalScene, Proposal, TrialLog, outcome_name
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, Outcome
from homegrasp.stages.scenes.grasp_testing import GraspTester
from homegrasp.stages.scenes.label_consistency import convex_pieces, hull_signed_distance
from homegrasp.stages.scenes.rendering import intrinsics, sample_views
from homegrasp.stages.scenes.scene_drop import CandidateObject, DropWorld, settle, world_points
from homegrasp.stages.scenes.scene_simulation import object_box_corners
from homegrasp.stages.scenes.sensor_noise import kinect_noise
from homegrasp.stages.sim.gripper_model import load_gripper
from homegrasp.stages.sim.scene_model import FurnitureModel, PlacedObject, SettledScene

from .proposers.base import GraspProposal, Observation, validate_proposals


@dataclass(frozen=True)
class CameraSampler:
    """Where views come from: (rng) -> (3,) camera origin and (rng) -> (3,) look-to point (world, m)."""

    sample_origin: Callable[[np.random.Generator], np.ndarray]
    sample_look_to: Callable[[np.random.Generator], np.ndarray]


@dataclass(frozen=True)
class WorkspaceTest:
    """(workspace index, (n, 2) xy) -> (n,) bool inside; and the tolerance below its height (m)."""

    contains: Callable[[int, np.ndarray], np.ndarray]
    height_tolerance_m: float


class SceneTesters:
    """The dataset's grasp testers of one scene state, built on first use and kept while the
    scene does not change (a failed attempt leaves it as it was): one per orientation count."""

    def __init__(self, scene: SettledScene, config: HomegraspConfig):
        self.scene = scene
        self.config = config
        self._testers: dict[int, GraspTester] = {}

    def get(self, orientations: int) -> GraspTester:
        if orientations not in self._testers:
            cfg = self.config.scenes.grasp_test.model_copy(update={"orientations": orientations})
            self._testers[orientations] = GraspTester(self.scene, self.config.gripper, cfg)
        return self._testers[orientations]

    def close(self) -> None:
        for t in self._testers.values():
            t.close()
        self._testers.clear()


class SimulatorAccess:
    """What the ``oracle`` may ask the simulator in one trial: the current scene, the view, the
    objects' grasp tables and the dataset's grasp test in all its orientations."""

    def __init__(self, testers: SceneTesters, T_world_cam: np.ndarray, depth_clean: np.ndarray,
                 segmentation: np.ndarray, grasp_table: Callable):
        self.scene = testers.scene
        self.config = testers.config
        self.T_world_cam = T_world_cam
        self.depth_clean = depth_clean
        self.segmentation = segmentation
        self.grasp_table = grasp_table   # object id -> GraspTable (object frame, unscaled)
        self._testers = testers

    def test(self, instance: int, T_world_tcp: np.ndarray, widths: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(n, 4, 4) grasp poses at ω = 0 (world) and widths (m) -> (n, orientations) outcome codes."""
        tester = self._testers.get(self.config.scenes.grasp_test.orientations)
        return tester.test(instance, T_world_tcp, widths, rng).outcomes


def nearest_instance(objects: dict[int, PlacedObject], point_world: np.ndarray,
                     pieces: dict[int, list[trimesh.Trimesh]] | None = None) -> int:
    """The instance whose collision hulls (scaled) are nearest to ``point_world`` (3,) (world, m):
    smallest signed distance (negative inside), so a TCP inside an object picks that object.

    pieces: optional instance -> ``convex_pieces`` of its hulls (object frame), built once per
    scene (``instance_pieces``) instead of at every call; the same distances either way."""
    best, best_d = -1, np.inf
    for i, o in sorted(objects.items()):
        T_obj_world = invert_transform(o.T_world_obj)
        p_obj = T_obj_world[:3, :3] @ point_world + T_obj_world[:3, 3]
        hulls = pieces[i] if pieces is not None and i in pieces else list(o.hulls)
        d = float(hull_signed_distance(hulls, p_obj[None])[0])
        if d < best_d:
            best, best_d = i, d
    return best


def instance_pieces(objects: dict[int, PlacedObject]) -> dict[int, list[trimesh.Trimesh]]:
    """instance -> the convex hull meshes of its (scaled) hulls in the object frame, for
    ``nearest_instance``: an instance keeps its hulls while it moves, so they are built once."""
    return {i: convex_pieces(list(o.hulls)) for i, o in objects.items()}


def execute_grasp(testers: SceneTesters, instance: int, T_world_tcp: np.ndarray, width_m: float,
                  rng: np.random.Generator) -> int:
    """Outcome code of the grasp T_world_tcp (4, 4) on ``instance``: the dataset's tester with this
    one orientation (ω = 0 of the given pose)."""
    return int(testers.get(1).test(instance, T_world_tcp[None], np.array([width_m]), rng).outcomes[0, 0])


def _placed(eval_scene: EvalScene, candidates: dict[str, CandidateObject]) -> dict[int, PlacedObject]:
    out = {}
    for o in eval_scene.objects:
        cand = candidates[o.object_id]
        out[o.instance] = PlacedObject(instance=o.instance, object_id=o.object_id, urdf_path=cand.urdf_path,
                                       scale=o.scale, T_world_obj=np.asarray(o.T_world_obj, dtype=np.float64),
                                       hulls=tuple(np.asarray(h) * o.scale for h in cand.hulls),
                                       mass_kg=cand.mass_kg, workspace_index=o.workspace_index)
    return out


def run_trials(eval_scene: EvalScene, furniture: FurnitureModel, candidates: dict[str, CandidateObject],
               grasp_table: Callable, cameras: CameraSampler, workspace: WorkspaceTest, config: HomegraspConfig,
               proposer, spec: str, slug: str, rng: np.random.Generator) -> tuple[TrialLog, dict[str, float]]:
    """Run the trial loop of ``proposer`` on ``eval_scene``; return its log and the process CPU seconds
    spent ({"proposer": ..., "trial": render, noise, execution and settling}; kept out of the log so
    that the unit's output is the same bytes on any machine).

    candidates: object id -> prepared object (URDF, unscaled hulls); grasp_table: object id ->
    its grasp table (for the oracle). Bugs in a proposer (an exception, an invalid proposal)
    propagate: the unit fails and the engine records it.
    """
    ev, sc = config.evaluation, config.scenes
    K = intrinsics(sc.render)
    hand_boxes = load_gripper(config.gripper).box_envelope()  # what a proposer sees of the hand
    objects = _placed(eval_scene, candidates)
    pieces = instance_pieces(objects)  # for nearest_instance: built once, not per executed grasp
    heights = {o.instance: o.workspace_height_m for o in eval_scene.objects}
    limit = ev.consecutive_failure_limit()
    max_attempts = ev.max_attempts_per_object * len(objects)
    uses_seg = bool(getattr(proposer, "uses_segmentation", False))
    uses_sim = bool(getattr(proposer, "uses_simulator", False))
    settle_cfg = sc.drop.model_copy(update={"settle_time_s": ev.settle_after_removal_s})
    attempts: list[Attempt] = []
    visible_ever: set[int] = set()
    cleared: list[int] = []
    fell: list[int] = []
    failures_in_a_row = 0
    stop = "attempt_limit"
    cpu = {"trial": 0.0, "proposer": 0.0}
    testers: SceneTesters | None = None
    with DropWorld(furniture, sc.drop, renderer=sc.render.renderer) as dw:
        bodies = {}
        for i, o in sorted(objects.items()):
            cand = candidates[o.object_id]
            bodies[i] = dw.world.load_object(cand.urdf_path, o.T_world_obj, o.scale, *cand.friction)
        try:
            for index in range(max_attempts):
                if not objects:
                    stop = "cleared"
                    break
                t0 = time.process_time()
                scene = SettledScene(scene_id=eval_scene.scene_id, furniture=furniture,
                                     objects=tuple(objects[i] for i in sorted(objects)))
                if testers is None:
                    testers = SceneTesters(scene, config)
                views, _ = sample_views(dw.world, 1, sc.render, dw.segment_of_body(bodies), cameras.sample_origin,
                                        cameras.sample_look_to, rng, object_box_corners(scene))
                view = views[0]
                depth = kinect_noise(view.depth, sc.noise, rng) if sc.noise.enabled else view.depth.copy()
                ids, counts = np.unique(view.segmentation, return_counts=True)
                visible = sorted(int(v) - SEG_FIRST_OBJECT for v, c in zip(ids, counts)
                                 if v >= SEG_FIRST_OBJECT and c >= sc.render.min_visible_pixels)
                visible_ever.update(visible)
                sim = (SimulatorAccess(testers, view.T_world_cam, view.depth, view.segmentation, grasp_table)
                       if uses_sim else None)
                obs = Observation(depth=depth, K=K, gripper=hand_boxes,
                                  segmentation=view.segmentation.copy() if uses_seg else None, simulator=sim)
                t_render = time.process_time() - t0
                t1 = time.process_time()
                proposals = validate_proposals(spec, proposer.propose(obs, rng))
                t_prop = time.process_time() - t1
                T_world_cam = view.T_world_cam.tolist()
                cpu["proposer"] += t_prop
                cpu["trial"] += t_render
                if not proposals:
                    attempts.append(Attempt(index=index, T_world_cam=T_world_cam, visible_instances=visible,
                                            n_proposals=0))
                    stop = "nothing_proposed"
                    break
                t2 = time.process_time()
                best: GraspProposal = max(proposals, key=lambda p: p.quality)  # first of equal quality
                T_world_tcp = view.T_world_cam @ best.T_cam_grasp
                target = nearest_instance(objects, T_world_tcp[:3, 3], pieces)
                code = execute_grasp(testers, target, T_world_tcp, best.width_m, rng)
                fell_now: list[int] = []
                if code == Outcome.SUCCESS:
                    failures_in_a_row = 0
                    cleared.append(target)
                    dw.world.remove_body(bodies.pop(target))
                    del objects[target]
                    testers.close()   # the scene changed: new testers for the next state
                    testers = None
                    fell_now = _settle_rest(dw, bodies, objects, heights, workspace, settle_cfg)
                    fell.extend(fell_now)
                else:
                    failures_in_a_row += 1
                attempts.append(Attempt(
                    index=index, T_world_cam=T_world_cam, visible_instances=visible, n_proposals=len(proposals),
                    proposal=Proposal(T_cam_grasp=np.asarray(best.T_cam_grasp).tolist(), width_m=best.width_m,
                                      quality=best.quality),
                    target_instance=target, target_object_id=scene_object_id(eval_scene, target), outcome=code,
                    outcome_name=outcome_name(code), fell_instances=fell_now))
                cpu["trial"] += time.process_time() - t2
                if failures_in_a_row >= limit:
                    stop = "consecutive_failures"
                    break
            else:
                if not objects:
                    stop = "cleared"
        finally:
            if testers is not None:
                testers.close()
    log = TrialLog(scene_id=eval_scene.scene_id, setup=eval_scene.setup, proposer=spec, proposer_slug=slug,
                   object_ids=[o.object_id for o in eval_scene.objects], attempts=attempts,
                   visible_ever=sorted(visible_ever), cleared=cleared, fell=fell, stop_reason=stop)
    return log, cpu


def scene_object_id(eval_scene: EvalScene, instance: int) -> str:
    return next(o.object_id for o in eval_scene.objects if o.instance == instance)


def _settle_rest(dw: DropWorld, bodies: dict[int, int], objects: dict[int, PlacedObject], heights: dict[int, float],
                 workspace: WorkspaceTest, settle_cfg) -> list[int]:
    """Settle the remaining objects after a removal, update their poses, and remove (returning
    their instances) those that left their workspace meanwhile (fell off, or rest outside it)."""
    if not bodies:
        return []
    settle(dw.world, list(bodies.values()), settle_cfg)
    fallen = []
    for i in sorted(bodies):
        o = objects[i]
        T = dw.world.pose(bodies[i])
        pts = world_points(o.hulls, T)
        below = pts[:, 2].min() < heights[i] - workspace.height_tolerance_m
        outside = not bool(np.asarray(workspace.contains(o.workspace_index, T[None, :2, 3]))[0])
        if below or outside:
            fallen.append(i)
            dw.world.remove_body(bodies.pop(i))
            del objects[i]
        else:
            objects[i] = PlacedObject(instance=i, object_id=o.object_id, urdf_path=o.urdf_path, scale=o.scale,
                                      T_world_obj=T, hulls=o.hulls, mass_kg=o.mass_kg,
                                      workspace_index=o.workspace_index)
    return fallen
