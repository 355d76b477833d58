"""Pure array functions behind the two training views (no I/O).

Frames: camera = OpenCV (x right, y down, z forward); pixel (u, v) = (column, row),
integer pixel coordinates at pixel centres; quaternions wxyz with w >= 0 — the
conventions and their helpers (``project``, ``quat_to_matrix``, ...) are those of
``homegrasp.schemas.conventions``, shared with the pipeline.
"""

from __future__ import annotations

import numpy as np

from homegrasp.schemas.conventions import canonical_quat, project, quat_multiply, quat_to_matrix, visible_first
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT  # 0 nothing, 1 floor, 2 furniture, 3 + i instance i


def gpnetplus_targets(depth: np.ndarray, seg: np.ndarray, uv: np.ndarray, quat: np.ndarray, width: np.ndarray,
                      success: np.ndarray, psi: np.ndarray, max_opening_m: float,
                      depth_range: tuple[float, float], contact_depth: np.ndarray | None = None,
                      max_contact_error_m: float | None = None, tcp_cam: np.ndarray | None = None
                      ) -> dict[str, np.ndarray]:
    """Per-pixel GP-net+ targets of one image (thesis §5.3, SPEC §8).

    depth: (H, W) float noisy depth (m, 0 = invalid); seg: (H, W) int segmentation;
    uv: (n, 2) int pixel of each grasp's visible contact; quat: (n, 4) wxyz R_cam_grasp;
    width: (n,) m; success: (n,) bool; psi: (n,) rad.
    Returns
      success  (H, W) bool: a successful grasp's contact;
      negative (H, W) bool: a tested, failed grasp's contact, or a non-object pixel
               (segmentation < 3) whose depth is valid and inside ``depth_range``
               (outside it the input carries no depth, so the pixel has no label);
      quat     (4, H, W) float32: the grasp quaternion at grasp pixels, 0 elsewhere (with
               ``tcp_cam`` (n, 3): turned by ``visible_first``, x from the visible contact inwards);
      width    (H, W) float32: ν = width / max_opening_m at grasp pixels, 0 elsewhere.
    Two grasps on one pixel: a success beats a failure, then the smaller psi wins
    (the projection rule, Algorithm 5.3).

    With ``contact_depth`` ((n,) m, the camera z of each grasp's visible contact) and
    ``max_contact_error_m``, a successful grasp whose pixel's ``depth`` differs from its contact's
    depth by more than that is left unlabelled (neither success nor negative): the input shows
    another surface there (the sensor model's bilinear jitter mixes object and background depth at
    silhouettes), and a network that learnt the grasp at that pixel would put the TCP off the
    object when its pixel is de-projected (``gpnetplus`` proposer).
    """
    H, W = depth.shape
    lo, hi = depth_range
    valid = (depth > 0) & (depth >= lo) & (depth <= hi)
    negative = (seg < SEG_FIRST_OBJECT) & valid
    success_mask = np.zeros((H, W), dtype=bool)
    quat_map = np.zeros((4, H, W), dtype=np.float32)
    width_map = np.zeros((H, W), dtype=np.float32)
    if len(uv):
        uv = np.asarray(uv, dtype=np.int64)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        idx = np.flatnonzero(inside)
        # winners last: failures before successes, larger psi before smaller psi
        idx = idx[np.lexsort((-np.asarray(psi)[idx], np.asarray(success)[idx]))]
        flat = uv[idx, 1] * W + uv[idx, 0]
        _, last = np.unique(flat[::-1], return_index=True)
        win = idx[::-1][last]
        u, v = uv[win, 0], uv[win, 1]
        s = np.asarray(success, dtype=bool)[win]
        keep = np.ones(len(win), dtype=bool)
        if contact_depth is not None and max_contact_error_m is not None:
            off = np.abs(depth[v, u].astype(np.float64) - np.asarray(contact_depth, dtype=np.float64)[win])
            keep = ~s | (off <= max_contact_error_m)
        u, v, s, win = u[keep], v[keep], s[keep], win[keep]
        negative[v, u] = ~s
        success_mask[v, u] = s
        q = np.asarray(quat, dtype=np.float32)[win]
        if tcp_cam is not None:
            q = visible_first(q, np.asarray(tcp_cam)[win], np.asarray(width)[win])
        quat_map[:, v, u] = q.T
        width_map[v, u] = (np.asarray(width, dtype=np.float64)[win] / max_opening_m).astype(np.float32)
    return {"success": success_mask, "negative": negative, "quat": quat_map, "width": width_map}


def vgqcnn_crop(depth: np.ndarray, K: np.ndarray, tcp_cam: np.ndarray, quat: np.ndarray, crop_px: float,
                out_px: int = 32, align: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """The VGQ-CNN input of one grasp (thesis §3.4): a depth crop centred on the projected TCP.

    depth: (H, W) float depth (m); K: (3, 3); tcp_cam: (3,) TCP in the camera frame (m);
    quat: (4,) wxyz R_cam_grasp. The crop spans ``crop_px`` source pixels and is
    resampled to ``out_px`` × ``out_px`` by nearest neighbour, the TCP pixel landing on
    output pixel (out_px // 2, out_px // 2) (source pixels outside the image read 0 = invalid). With ``align`` the crop is rotated about the TCP pixel
    so the projected closing axis (grasp x) points right, as in the aligned images of
    Dex-Net / VG-dset; the quaternion is then expressed in the camera frame rotated
    by the same angle about its optical axis, so image and pose stay consistent.
    Returns (crop (out_px, out_px) float32, quat (4,) float32 wxyz, theta rad).
    """
    tcp = np.asarray(tcp_cam, dtype=np.float64)
    uv_t = project(tcp, K)
    theta = 0.0
    if align:
        x_axis = quat_to_matrix(quat)[:, 0]
        d = project(tcp + 0.01 * x_axis, K) - uv_t
        theta = float(np.arctan2(d[1], d[0]))
    c, s = np.cos(theta), np.sin(theta)
    step = crop_px / out_px
    offs = (np.arange(out_px) - out_px // 2) * step  # the TCP lands on output pixel (out_px // 2, out_px // 2)
    a, b = np.meshgrid(offs, offs)  # a along the aligned x (columns), b along aligned y (rows)
    u = np.rint(uv_t[0] + a * c - b * s).astype(np.int64)
    v = np.rint(uv_t[1] + a * s + b * c).astype(np.int64)
    H, W = depth.shape
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    crop = np.zeros((out_px, out_px), dtype=np.float32)
    crop[inside] = depth[v[inside], u[inside]]
    q_rot = np.array([np.cos(theta / 2), 0.0, 0.0, -np.sin(theta / 2)])  # R_aligned_cam = Rz(-theta)
    q = canonical_quat(quat_multiply(q_rot, quat)).astype(np.float32)
    return crop, q, theta
