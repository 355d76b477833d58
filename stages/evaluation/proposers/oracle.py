"""The ``oracle`` proposer: the simulator's own 12-orientation grasp test on visible sampled grasps.

An upper bound for a learner trained on the dataset's labels (it says how good the labels
could make one): per trial, for each object instance visible in the view (in a random
order), draw up to ``grasps_per_object`` of its sampled grasps (the dataset's drawing:
without replacement, scaled and posed like the instance), keep those whose nearer contact is
visible (projected into the image, on the instance in the segmentation, within
``max_deprojection_error_m`` of the clean depth: Algorithm 5.3's rule, without the ray test),
and test them with the dataset's tester in all orientations. Every successful run of
orientations is a proposal at its median orientation, with quality = run length /
orientations (+ ``ORACLE_TIE_BREAK_WEIGHT`` ε_FC to break ties). The search stops once ``enough`` successful grasps
were found.

It uses the simulator (``uses_simulator``); the trial loop executes its best proposal with the
same tester, so its GSR is ~1 and its CR is limited by what the sampled grasps reach.
"""

from __future__ import annotations

import numpy as np

from homegrasp.schemas.conventions import invert_transform, project
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, Outcome
from homegrasp.schemas.tolerances import IN_FRONT_M, ORACLE_TIE_BREAK_WEIGHT
from homegrasp.stages.scenes.contact_projection import nearer_contact
from homegrasp.stages.scenes.grasp_testing import circular_success_runs, orientation_poses
from homegrasp.stages.scenes.scene_simulation import instance_grasps

from .base import GraspProposal, Observation


class OracleProposer:
    uses_segmentation = True
    uses_simulator = True

    def __init__(self, grasps_per_object: int = 12, enough: int = 3, max_deprojection_error_m: float = 0.01):
        if grasps_per_object < 1 or enough < 1:
            raise ValueError("grasps_per_object and enough must be >= 1")
        self.grasps_per_object = int(grasps_per_object)
        self.enough = int(enough)
        self.max_err = float(max_deprojection_error_m)

    def propose(self, obs: Observation, rng: np.random.Generator) -> list[GraspProposal]:
        sim = obs.simulator
        if sim is None:
            raise ValueError("the oracle needs the simulator (uses_simulator)")
        seg, depth = sim.segmentation, sim.depth_clean
        h, w = seg.shape
        T_cam_world = invert_transform(sim.T_world_cam)
        n_orient = sim.config.scenes.grasp_test.orientations
        present = {int(v) - SEG_FIRST_OBJECT for v in np.unique(seg) if v >= SEG_FIRST_OBJECT}
        objects = [o for o in sim.scene.objects if o.instance in present]
        out: list[GraspProposal] = []
        for k in rng.permutation(len(objects)):
            obj = objects[int(k)]
            drawn = instance_grasps(sim.grasp_table(obj.object_id), obj, self.grasps_per_object, rng)
            if not len(drawn.pick):
                continue
            c_cam = drawn.contacts @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
            p = nearer_contact(c_cam)
            ok = p[:, 2] > IN_FRONT_M
            uv = np.full((len(p), 2), -1, dtype=np.int64)
            uv[ok] = np.round(project(p[ok], obs.K)).astype(np.int64)
            ok &= (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            rows = np.flatnonzero(ok)
            ok[rows] = (seg[uv[rows, 1], uv[rows, 0]] == SEG_FIRST_OBJECT + obj.instance) & \
                (np.abs(depth[uv[rows, 1], uv[rows, 0]] - p[rows, 2]) <= self.max_err)
            sel = np.flatnonzero(ok)
            if not len(sel):
                continue
            outcomes = sim.test(obj.instance, drawn.T_world_tcp[sel], drawn.width[sel], rng)
            poses = orientation_poses(drawn.T_world_tcp[sel], n_orient)
            eps = sim.grasp_table(obj.object_id).eps_fc[drawn.pick[sel]]
            for j in range(len(sel)):
                row = outcomes[j]
                for _, median in circular_success_runs(row):
                    run_len = _run_length(row == Outcome.SUCCESS, median)
                    out.append(GraspProposal(T_cam_grasp=T_cam_world @ poses[j, median], width_m=float(drawn.width[sel[j]]),
                                             quality=run_len / n_orient + ORACLE_TIE_BREAK_WEIGHT * float(eps[j])))
            if len(out) >= self.enough:
                break
        return out


def _run_length(success: np.ndarray, index: int) -> int:
    """Length of the circular run of True in ``success`` containing ``index``."""
    n = len(success)
    if success.all():
        return n
    length = 1
    for step in (1, -1):
        k = (index + step) % n
        while success[k] and k != index:
            length += 1
            k = (k + step) % n
    return length
