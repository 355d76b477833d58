"""A "perfectly trained GP-net+" for the evaluation harness: the oracle's labels, written as GP-net+ output
maps, decoded by exactly the ``gpnetplus`` proposer's decoding (``proposals_from_maps``).

Per trial the ``oracle`` proposer finds the view's successful grasps with the simulator (T_cam_grasp at the
median of each successful run of orientations, width = contact distance). Each becomes what the training
labels make of it (``training.views.gpnetplus_targets``, Algorithm 5.3): at the pixel of its visible contact
(the one nearer the camera, ``contact_projection.nearer_contact``) the grasp quaternion R_cam_grasp
(``visible_first``: x from the visible contact inwards), the
relative width ν = w / w_max and a confidence ĝc (the oracle's quality, mapped into [threshold, 1]), where
the noisy depth meets the contact (``max_contact_error_m``, the loader's rule for success labels). The
maps then go through ``proposals_from_maps`` with the noisy depth of the observation, as a network's maps
would. Its GSR next to the oracle's says what the decoding (pixel -> contact -> TCP) loses on a perfect
network; it is not a proposer a user would deploy (it uses the simulator).

    homegrasp evaluate --preset sim-tabletop --proposer bench/label_maps.py:make_proposer --out eval
"""

from __future__ import annotations

import numpy as np

from homegrasp.pipeline.io.shards import open_shard, read_all_grasps, read_grasp_offsets
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.conventions import matrix_to_quat, project, quat_to_matrix
from homegrasp.stages.evaluation.proposers.base import GraspProposal, Observation
from homegrasp.stages.evaluation.proposers.gpnetplus import proposals_from_maps
from homegrasp.stages.evaluation.proposers.oracle import OracleProposer
from homegrasp.training.loader import MAX_CONTACT_ERROR_M, SCENES_STAGE, GraspDataset
from homegrasp.training.views import visible_first


def label_maps(proposals: list[GraspProposal], K: np.ndarray, depth: np.ndarray, max_opening_m: float,
               threshold: float, max_contact_error_m: float | None = MAX_CONTACT_ERROR_M
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grasps (camera frame) -> GP-net+ maps (gc (H, W), quat (4, H, W) wxyz, ν (H, W)) at their visible
    contacts' pixels, where ``depth`` (H, W) (the noisy input, m) lies within ``max_contact_error_m`` of
    the contact's depth (the loader's rule; None: everywhere); a pixel taken twice keeps the higher quality."""
    H, W = depth.shape
    gc, quat, nu = np.zeros((H, W)), np.zeros((4, H, W)), np.zeros((H, W))
    q = np.array([p.quality for p in proposals])
    lo, hi = (q.min(), q.max()) if len(q) else (0.0, 1.0)
    for p, qual in sorted(zip(proposals, q), key=lambda t: t[1]):
        R, t, w = p.T_cam_grasp[:3, :3], p.T_cam_grasp[:3, 3], p.width_m
        ends = np.stack([t - 0.5 * w * R[:, 0], t + 0.5 * w * R[:, 0]])
        visible = ends[int(np.argmin(np.linalg.norm(ends, axis=1)))]
        u, v = np.round(project(visible, K)).astype(int)
        if not (0 <= u < W and 0 <= v < H):
            continue
        if max_contact_error_m is not None and abs(float(depth[v, u]) - visible[2]) > max_contact_error_m:
            continue
        gc[v, u] = threshold + (1.0 - threshold) * ((qual - lo) / (hi - lo) if hi > lo else 1.0)
        quat[:, v, u] = visible_first(matrix_to_quat(R)[None], t[None], np.array([w]))[0]
        nu[v, u] = w / max_opening_m
    return gc, quat, nu


class LabelMapProposer:
    uses_segmentation = True
    uses_simulator = True

    def __init__(self, grasps_per_object: int = 12, enough: int = 3, threshold: float = 0.29, nms_px: int = 11,
                 max_contact_error_m: float | None = MAX_CONTACT_ERROR_M):
        self.oracle = OracleProposer(grasps_per_object=grasps_per_object, enough=enough)
        self.threshold, self.nms_px = float(threshold), int(nms_px)
        self.max_contact_error_m = max_contact_error_m

    def propose(self, obs: Observation, rng: np.random.Generator) -> list[GraspProposal]:
        labels = self.oracle.propose(obs, rng)
        gc, quat, nu = label_maps(labels, obs.K, obs.depth, obs.gripper.max_opening_m, self.threshold,
                                  self.max_contact_error_m)
        return proposals_from_maps(gc, quat, nu, obs.depth, obs.K, obs.gripper.max_opening_m, self.threshold,
                                   self.nms_px, 50)


def make_proposer(**options) -> LabelMapProposer:
    return LabelMapProposer(**options)


def label_roundtrip(root: str, split: str, max_contact_error_m: float | None = MAX_CONTACT_ERROR_M,
                    images: int | None = None, depth: str = "noisy") -> dict[str, np.ndarray]:
    """The same check offline, on a dataset root: each image's GP-net+ targets (``GraspDataset``, with
    ``max_contact_error_m``) as the maps of a perfect network, decoded by ``proposals_from_maps`` with
    the image's ``depth`` ("noisy": the network's input, "clean": the rendered depth), against the
    stored grasps of the labelled pixels. Returns per decoded grasp ``tcp_error_m`` (‖decoded TCP -
    stored TCP‖), ``rotation_error_rad`` (to the stored rotation turned by ``visible_first``),
    ``width_error_m``, ``turned`` (bool: ``visible_first`` turned the stored rotation), plus
    ``stored_successes`` (1-element: successes stored in those images, labelled or not)."""
    ds = GraspDataset(root, split, max_contact_error_m=max_contact_error_m)
    store = open_store(root)
    shards: dict[str, dict] = {}
    tcp_err, rot_err, w_err, turned, stored = [], [], [], [], 0
    for i in range(len(ds) if images is None else min(images, len(ds))):
        it = ds[i]
        if it["shard"] not in shards:
            sh = open_shard(store.unit_dir(SCENES_STAGE, it["shard"]))
            shards[it["shard"]] = {"shard": sh, "offsets": read_grasp_offsets(sh), "grasps": read_all_grasps(sh)}
        s = shards[it["shard"]]
        m = it["image_row"]
        r = slice(int(s["offsets"][m]), int(s["offsets"][m + 1]))
        g = {k: s["grasps"][k][r] for k in ("uv", "tcp_cam", "quat_cam", "width", "success")}
        stored += int(g["success"].sum())
        d = it["depth"] if depth == "noisy" else np.asarray(s["shard"]["images/depth_clean"][m])
        label = it["success"] & (d > 0)
        rows = np.flatnonzero(g["success"] & label[g["uv"][:, 1], g["uv"][:, 0]])
        rows = rows[np.lexsort((g["uv"][rows, 0], g["uv"][rows, 1]))]     # the decoder's order: row-major
        props = proposals_from_maps(label.astype(np.float64), it["quat"], it["width"], d, it["K"], ds.max_opening_m,
                                    0.5, 1, label.size)
        if len(props) != len(rows):
            raise AssertionError(f"{it['shard']} image {m}: {len(props)} proposals for {len(rows)} labelled successes")
        q = visible_first(g["quat_cam"][rows], g["tcp_cam"][rows], g["width"][rows])
        turned += (np.abs(np.sum(q * g["quat_cam"][rows], axis=1)) < 0.5).tolist()
        for p, j, qj in zip(props, rows, q):
            R = quat_to_matrix(qj)
            tcp_err.append(float(np.linalg.norm(p.T_cam_grasp[:3, 3] - g["tcp_cam"][j])))
            rot_err.append(float(np.arccos(np.clip((np.trace(R.T @ p.T_cam_grasp[:3, :3]) - 1) / 2, -1.0, 1.0))))
            w_err.append(abs(p.width_m - float(g["width"][j])))
    return {"tcp_error_m": np.array(tcp_err), "rotation_error_rad": np.array(rot_err),
            "width_error_m": np.array(w_err), "turned": np.array(turned, dtype=bool),
            "stored_successes": np.array([stored])}
