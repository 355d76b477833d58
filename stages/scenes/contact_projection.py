"""Algorithm 5.3 (SPEC §6): project the tested grasps into one image, keep the visible ones.

Per grasp record (one per circular run of successes, or one for a failed grasp):
1. of its two contacts, the one nearer the camera is the visible candidate;
2. project it with K; skip it outside the image (or behind the camera);
3. de-project the pixel with the **clean** depth; visible only if the de-projected
   point lies within 0.01 m of the contact and a ray from the camera towards the
   contact hits the grasp's own object first;
4. per pixel a success beats a failure, the smaller Ψ wins among successes, and
   among failures the first record stays (the thesis' sequential rule).

Angles: Ψ = angle between the grasp z-axis (approach) and the camera principal ray
(+z of the camera): 0 = approaching along the view direction, from the front.
β = angle between the approach direction's reverse (−z) and world +z:
0 = top grasp, > 90° = approaching from below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from homegrasp.schemas.config.scenes import ProjectionConfig
from homegrasp.schemas.conventions import deproject, invert_transform, matrix_to_quat, project
from homegrasp.schemas.tolerances import IN_FRONT_M
from homegrasp.stages.sim.physics import PhysicsWorld


@dataclass(frozen=True)
class GraspRecords:
    """Tested grasp records of a scene, world frame (n rows).

    contacts:          (n, 2, 3) float64 jaw contacts (m, world), already scaled by s
    T_world_tcp:       (n, 4, 4) float64 TCP pose at the stored orientation
    width:             (n,) float64 contact distance (m)
    success:           (n,) bool, the stored orientation succeeded
    eps_fc:            (n,) float64
    instance:          (n,) int, object instance in the scene
    grasp_index:       (n,) int, row in the object's grasp table
    run_index:         (n,) int, which circular success run (0 for failures)
    orientation_index: (n,) int, omega index of the stored orientation
    outcomes:          (n, 12) uint8 outcome code per orientation
    """

    contacts: np.ndarray
    T_world_tcp: np.ndarray
    width: np.ndarray
    success: np.ndarray
    eps_fc: np.ndarray
    instance: np.ndarray
    grasp_index: np.ndarray
    run_index: np.ndarray
    orientation_index: np.ndarray
    outcomes: np.ndarray

    def __len__(self) -> int:
        return len(self.width)


def nearer_contact(contacts_cam: np.ndarray) -> np.ndarray:
    """(n, 2, 3) camera-frame contacts -> (n, 3) the one nearer the camera origin."""
    d = np.linalg.norm(contacts_cam, axis=2)
    pick = np.argmin(d, axis=1)
    return contacts_cam[np.arange(len(contacts_cam)), pick]


def psi_beta(R_world_tcp: np.ndarray, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3, 3) grasp rotations and a camera pose -> Ψ and β, each (n,) radians."""
    z = R_world_tcp[:, :, 2]
    ray = T_world_cam[:3, 2]
    psi = np.arccos(np.clip(z @ ray, -1.0, 1.0))
    beta = np.arccos(np.clip(-z[:, 2], -1.0, 1.0))
    return psi, beta


def per_pixel_winners(pixel: np.ndarray, success: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Indices of the records kept, one per distinct pixel id, sorted by pixel id.

    A success beats a failure; among successes the smaller Ψ wins; among failures
    (and exact Ψ ties) the earlier record stays.
    """
    n = len(pixel)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    psi_key = np.where(success, psi, 0.0)
    order = np.lexsort((np.arange(n), psi_key, ~success, pixel))
    first = np.ones(n, dtype=bool)
    first[1:] = pixel[order][1:] != pixel[order][:-1]
    return order[first]


def visible_contacts(contacts: np.ndarray, instance: np.ndarray, T_world_cam: np.ndarray, K: np.ndarray,
                     depth_clean: np.ndarray, body_of_instance: np.ndarray, world: PhysicsWorld,
                     cfg: ProjectionConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 1-3 for (n, 2, 3) world contacts of grasps on object ``instance`` ((n,) int):
    which grasps' nearer contact is visible in one image (before the per-pixel rule).

    Returns the visible rows ((m,) int64, ascending), every row's pixel ((n, 2) int64 (u, v);
    -1 behind the camera) and its nearer contact in the camera frame ((n, 3) m). Depends on
    the contacts and the image only, never on a grasp's outcome.
    """
    h, w = depth_clean.shape
    n = len(contacts)
    T_cam_world = invert_transform(T_world_cam)
    c_cam = np.asarray(contacts, dtype=np.float64) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    p = nearer_contact(c_cam) if n else np.zeros((0, 3))
    keep = p[:, 2] > IN_FRONT_M
    uv = np.full((n, 2), -1, dtype=np.int64)
    if keep.any():
        uv[keep] = np.round(project(p[keep], K)).astype(np.int64)
    keep &= (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    idx = np.nonzero(keep)[0]
    d = depth_clean[uv[idx, 1], uv[idx, 0]].astype(np.float64)
    back = deproject(uv[idx], d, K)
    ok = (d > 0) & (np.linalg.norm(back - p[idx], axis=1) < cfg.max_deprojection_error_m)
    idx = idx[ok]
    if len(idx):
        # Ray from the camera centre towards the contact, a little beyond it so that it
        # reaches the collision hull even where the hull sits just under the visual surface.
        origin = T_world_cam[:3, 3]
        c_world = (T_world_cam[:3, :3] @ p[idx].T).T + origin
        direction = c_world - origin
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        hit, _ = world.ray_test(np.broadcast_to(origin, c_world.shape), c_world + cfg.ray_overshoot_m * direction)
        idx = idx[hit == body_of_instance[np.asarray(instance)[idx]]]
    return idx, uv, p


def visible_grasps(records: GraspRecords, T_world_cam: np.ndarray, K: np.ndarray, depth_clean: np.ndarray,
                   depth_noisy: np.ndarray, body_of_instance: np.ndarray, world: PhysicsWorld,
                   cfg: ProjectionConfig,
                   seen: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The visible grasp records of one image, as shard columns (keys of SHARD_LAYOUT's
    ``grasps`` group without the prefix), rows sorted by pixel (v, then u).

    T_world_cam: (4, 4) camera pose (OpenCV frame); K: (3, 3); depths: (H, W) float32 m
    (clean decides visibility, noisy only sets ``noisy_valid``: any (H, W) array that is > 0
    where the noisy depth is valid will do, e.g. its unpacked validity bits); body_of_instance: (n_inst,)
    pybullet body id of each instance in ``world`` (used by the ray test).
    seen: optional, steps 1-3 of this image for ``records`` as ``visible_contacts`` returns them
    (visible rows; pixel and camera-frame nearer contact of at least those rows), when the
    caller already has them (``ContactsSeen.of_records``); computed here otherwise.
    """
    h, w = depth_clean.shape
    n = len(records)
    T_cam_world = invert_transform(T_world_cam)
    if seen is None:
        seen = visible_contacts(records.contacts, records.instance, T_world_cam, K, depth_clean, body_of_instance,
                                world, cfg)
    idx, uv, p = seen
    R_wt = records.T_world_tcp[idx, :3, :3]
    psi, beta = psi_beta(R_wt, T_world_cam)
    success = records.success[idx].astype(bool)
    win = per_pixel_winners(uv[idx, 1] * w + uv[idx, 0], success, psi)
    sel = idx[win]
    psi, beta, success = psi[win], beta[win], success[win]
    R_cam_tcp = T_cam_world[:3, :3] @ records.T_world_tcp[sel, :3, :3]
    tcp_cam = records.T_world_tcp[sel, :3, 3] @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    u, v = uv[sel, 0], uv[sel, 1]
    return {
        "uv": uv[sel].astype(np.int32),
        "quat_cam": (matrix_to_quat(R_cam_tcp) if len(sel) else np.zeros((0, 4))).astype(np.float32),
        "tcp_cam": tcp_cam.astype(np.float32),
        "width": records.width[sel].astype(np.float32),
        "success": success,
        "psi": psi.astype(np.float32),
        "beta": beta.astype(np.float32),
        "contact_depth": p[sel, 2].astype(np.float32),
        "eps_fc": records.eps_fc[sel].astype(np.float32),
        "instance": records.instance[sel].astype(np.int32),
        "grasp_index": records.grasp_index[sel].astype(np.int32),
        "run_index": records.run_index[sel].astype(np.int16),
        "orientation_index": records.orientation_index[sel].astype(np.int16),
        "outcomes": records.outcomes[sel].astype(np.uint8).reshape(-1, records.outcomes.shape[1] if n else 12),
        "noisy_valid": depth_noisy[v, u] > 0,
    }


class ContactsSeen:
    """Steps 1-3 of Algorithm 5.3 for the drawn grasps of each instance in each of a scene's
    views, computed once and kept for the projection of the grasp records made from them.

    ``visible(instance, pick, contacts)`` tests the (n, 2, 3) world contacts of the grasps
    drawn for ``instance`` (``pick``: their sorted, distinct rows in the object's grasp table)
    in every view (``visible_contacts``) and keeps, per view, the visible rows with their
    pixels and camera-frame nearer contacts; it returns which grasps some view sees.
    ``of_records(records, j)`` puts those together for the records of view ``j`` in the form
    ``visible_grasps(seen=)`` takes. A record's contacts are those of its drawn grasp, and
    ``visible_contacts`` treats every row on its own, so the result is the one the records
    would get from ``visible_contacts`` themselves -- without a second pass of transforms,
    depth look-ups and ray tests. What is kept is only the visible rows.

    views: the scene's rendered views (``T_world_cam``, clean ``depth``); K: (3, 3);
    body_of_instance: (n_inst,) pybullet body of each instance in ``world`` (the ray test).
    """

    def __init__(self, views, K: np.ndarray, body_of_instance: np.ndarray, world: PhysicsWorld,
                 cfg: ProjectionConfig):
        self.views, self.K, self.body_of_instance, self.world, self.cfg = views, K, body_of_instance, world, cfg
        # instance -> (pick rows, [(visible drawn rows, their (m, 2) pixels, their (m, 3) contacts) per view])
        self._seen: dict[int, tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]] = {}

    def visible(self, instance: int, pick: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """(n,) bool: the drawn grasps of ``instance`` whose nearer contact some view sees."""
        n = len(pick)
        seen = np.zeros(n, dtype=bool)
        inst = np.full(n, instance, dtype=np.int64)
        per_view = []
        for v in self.views:
            rows, uv, p = visible_contacts(contacts, inst, v.T_world_cam, self.K, v.depth, self.body_of_instance,
                                           self.world, self.cfg)
            seen[rows] = True
            per_view.append((rows, uv[rows], p[rows]))
        self._seen[int(instance)] = (np.asarray(pick, dtype=np.int64), per_view)
        return seen

    def of_records(self, records: GraspRecords, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(visible record rows ascending, (n, 2) pixels, (n, 3) nearer contacts) of view ``j``
        for ``records`` made from grasps ``visible`` tested (rows it does not see keep pixel
        -1 and contact 0; ``visible_grasps`` reads only the visible rows)."""
        n = len(records)
        uv = np.full((n, 2), -1, dtype=np.int64)
        p = np.zeros((n, 3))
        ok = np.zeros(n, dtype=bool)
        for inst in np.unique(records.instance):
            pick, per_view = self._seen[int(inst)]
            rows_vis, uv_vis, p_vis = per_view[j]
            at = np.flatnonzero(records.instance == inst)
            row = np.searchsorted(pick, records.grasp_index[at])  # each record's drawn row
            # where each drawn row sits among the visible ones (-1: not visible in this view)
            slot = np.full(len(pick), -1, dtype=np.int64)
            slot[rows_vis] = np.arange(len(rows_vis))
            k = slot[row]
            hit = k >= 0
            ok[at[hit]] = True
            uv[at[hit]] = uv_vis[k[hit]]
            p[at[hit]] = p_vis[k[hit]]
        return np.flatnonzero(ok), uv, p
