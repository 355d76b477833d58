"""Hand-built scene shards for the dataset tests (balancing, loader, CLI), independent of the scene stage.

``make_shard`` builds the arrays of one shard of ``schemas.shard.SHARD_LAYOUT`` with
known, geometrically consistent values (small images, a few visible grasps per
image). ``STAGES`` is an engine plugin (``--stage-plugin``) that stands in for
``scenes.simulate`` so the real engine commits such shards with done records.
"""

from __future__ import annotations

import numpy as np

from homegrasp.pipeline.io.zarr_groups import write_group
from homegrasp.pipeline.stage import Stage, UnitContext
from homegrasp.schemas.conventions import canonical_quat, deproject, intrinsic_matrix, look_at, quat_to_matrix
from homegrasp.schemas.shard import SHARD_LAYOUT, SceneRecord, ShardAttrs

GRASPS_PER_IMAGE = 60


def make_shard(rng: np.random.Generator, unit_key: str, split: str, n_scenes: int = 2, images_per_scene: int = 2,
               grasps_per_image: int = GRASPS_PER_IMAGE, H: int = 24, W: int = 32) -> tuple[dict, dict]:
    """(arrays, attrs) of one shard. Object instance i covers a rectangle of its image; grasps lie on objects."""
    K = intrinsic_matrix(0.8 * W, 0.8 * W, W / 2 - 0.3, H / 2 + 0.2)
    n_images = n_scenes * images_per_scene
    depth_clean = np.full((n_images, H, W), 0.9, dtype=np.float32)
    seg = np.full((n_images, H, W), 2, dtype=np.uint16)         # furniture
    seg[:, -3:, :] = 1                                            # floor rows
    depth_clean[:, -3:, :] = 1.7                                  # beyond the 1.5 m normalisation bound
    seg[:, :2, :6] = 0                                            # nothing visible
    depth_clean[:, :2, :6] = 0.0
    scenes, poses, scales, obj_off = [], [], [], [0]
    T_world_cam = np.zeros((n_images, 4, 4))
    uv_all, quat_all, tcp_all, w_all, succ_all, psi_all, beta_all, cd_all = [], [], [], [], [], [], [], []
    inst_all, gidx_all, run_all, oi_all, out_all, nv_all, offsets = [], [], [], [], [], [], [0]
    for s in range(n_scenes):
        n_obj = 2
        scenes.append(SceneRecord(scene_id=f"{unit_key}-s{s}", split=split, furniture_id=f"table_{s}",
                                  seed_entropy=[1, 2, s], object_ids=[f"obj_{s}_{i}" for i in range(n_obj)],
                                  n_objects_requested=n_obj).model_dump(mode="json"))
        for i in range(n_obj):
            T = np.eye(4)
            T[:3, 3] = [0.1 * i, 0.0, 0.75]
            poses.append(T)
            scales.append(1.0)
        obj_off.append(obj_off[-1] + n_obj)
        for k in range(images_per_scene):
            m = s * images_per_scene + k
            eye = np.array([rng.uniform(-0.8, -0.3), rng.uniform(-0.3, 0.3), rng.uniform(1.0, 1.55)])
            T_world_cam[m] = look_at(eye, np.array([0.0, 0.0, 0.7]))
            boxes = [(3 * H // 24, 4 * W // 32, 13 * H // 24, 14 * W // 32),   # (v0, u0, v1, u1) of instance 0
                     (5 * H // 24, 16 * W // 32, 15 * H // 24, 28 * W // 32)]  # and of instance 1
            for i, (v0, u0, v1, u1) in enumerate(boxes):
                seg[m, v0:v1, u0:u1] = 3 + i
                depth_clean[m, v0:v1, u0:u1] = 0.6 + 0.05 * i + 0.002 * np.arange(u1 - u0)[None, :]
            obj_pix = np.argwhere(seg[m] >= 3)                     # (row, col)
            pick = rng.choice(len(obj_pix), size=min(grasps_per_image, len(obj_pix)), replace=False)
            vv, uu = obj_pix[pick, 0], obj_pix[pick, 1]
            g = len(pick)
            q = canonical_quat(rng.normal(size=(g, 4)))
            R = quat_to_matrix(q)                                  # R_cam_grasp
            cdep = depth_clean[m, vv, uu].astype(np.float64)
            contact = deproject(np.stack([uu, vv], 1), cdep, K)
            width = rng.uniform(0.02, 0.1, g)
            tcp = contact + R[:, :, 0] * (width / 2)[:, None]
            R_world = T_world_cam[m, :3, :3] @ R
            success = rng.random(g) < 0.3
            outcomes = rng.integers(1, 8, size=(g, 12)).astype(np.uint8)
            oi = rng.integers(0, 12, g)
            outcomes[np.flatnonzero(success), oi[success]] = 0
            uv_all.append(np.stack([uu, vv], 1))
            quat_all.append(q)
            tcp_all.append(tcp)
            w_all.append(width)
            succ_all.append(success)
            psi_all.append(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
            beta_all.append(np.arccos(np.clip(R_world[:, 2, 2], -1, 1)))
            cd_all.append(cdep)
            inst_all.append(seg[m, vv, uu].astype(np.int64) - 3)
            gidx_all.append(rng.integers(0, 300, g))
            run_all.append(np.zeros(g, dtype=np.int64))
            oi_all.append(oi)
            out_all.append(outcomes)
            nv_all.append(np.ones(g, dtype=bool))
            offsets.append(offsets[-1] + g)
    depth_noisy = depth_clean.copy()
    depth_noisy[:, 20 * H // 24, 0:5] = 0.0                        # sensor drop-outs on the furniture
    depth_noisy[:, 8 * H // 24, 5 * W // 32] = 0.0                 # and one on instance 0
    for m in range(n_images):                                      # flag grasps whose noisy depth is invalid
        nv_all[m] = depth_noisy[m, uv_all[m][:, 1], uv_all[m][:, 0]] > 0
    arrays = {
        "scenes/object_offsets": np.array(obj_off), "scenes/object_pose": np.array(poses),
        "scenes/object_scale": np.array(scales),
        "images/depth_clean": depth_clean, "images/depth_noisy": depth_noisy, "images/segmentation": seg,
        "images/intrinsics": np.repeat(K[None], n_images, 0), "images/T_world_cam": T_world_cam,
        "images/scene_index": np.repeat(np.arange(n_scenes), images_per_scene),
        "images/grasp_offsets": np.array(offsets),
        "grasps/uv": np.concatenate(uv_all), "grasps/quat_cam": np.concatenate(quat_all),
        "grasps/tcp_cam": np.concatenate(tcp_all), "grasps/width": np.concatenate(w_all),
        "grasps/success": np.concatenate(succ_all), "grasps/psi": np.concatenate(psi_all),
        "grasps/beta": np.concatenate(beta_all), "grasps/contact_depth": np.concatenate(cd_all),
        "grasps/eps_fc": rng.uniform(0, 1, offsets[-1]), "grasps/instance": np.concatenate(inst_all),
        "grasps/grasp_index": np.concatenate(gidx_all), "grasps/run_index": np.concatenate(run_all),
        "grasps/orientation_index": np.concatenate(oi_all), "grasps/outcomes": np.concatenate(out_all),
        "grasps/noisy_valid": np.concatenate(nv_all),
    }
    attrs = ShardAttrs(schema_version="1", unit_key=unit_key, scenes=scenes, image_width=W,
                       image_height=H).model_dump(mode="json")
    return arrays, attrs


def _list_units(config) -> list[str]:
    return [f"{split}-{i:05d}" for split in config.run.splits()
            for i in range(config.scenes.scenes_per_split.get(split, 0))]


def _run(ctx: UnitContext) -> None:
    split = ctx.key.split("-")[0]
    arrays, attrs = make_shard(ctx.rng, ctx.key, split)
    ctx.out_dir.rmdir()  # the shard group is the unit directory itself; write_group creates it
    write_group(ctx.out_dir, SHARD_LAYOUT, arrays, attrs)


STAGES = (
    Stage(name="scenes.simulate", inputs=(), config_sections=("scenes",), version="fixture-1",
          list_units=_list_units, run_unit=_run, description="hand-built shards for dataset tests"),
)
