"""CPU cost of the per-view steps of scenes.simulate at the configured resolution.

Builds a box table with a handful of box objects (real pybullet), then measures per
view: rendering (TinyRenderer and, where it loads, EGL), the Kinect noise model, and
the contact projection of a batch of grasp records. Prints JSON and a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from homegrasp.schemas.config import load_config  # noqa: E402
from homegrasp.schemas.conventions import look_at, make_transform  # noqa: E402
from homegrasp.stages.scenes.contact_projection import GraspRecords, visible_grasps  # noqa: E402
from homegrasp.stages.scenes.rendering import intrinsics, render  # noqa: E402
from homegrasp.stages.scenes.sensor_noise import kinect_noise  # noqa: E402
from homegrasp.stages.sim.physics import PhysicsWorld  # noqa: E402

import scenes_fixtures as F  # noqa: E402


def _cpu(fn, repeats: int) -> float:
    t0 = time.process_time()
    for _ in range(repeats):
        fn()
    return (time.process_time() - t0) / repeats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--grasps", type=int, default=3000, help="grasp records projected per view")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    cfg = load_config(args.preset).scenes
    rng = np.random.default_rng(0)
    tmp = Path(tempfile.mkdtemp(prefix="hgviews"))
    fm = F.table(tmp)
    cube = F.cube_object(tmp, "cube", 0.05)
    T_cam = look_at(np.array([0.0, -1.0, 1.3]), np.array([0.0, 0.0, 0.7]))
    result: dict = {"preset": args.preset, "width": cfg.render.width, "height": cfg.render.height}
    for renderer in ("tiny", "egl"):
        with PhysicsWorld(renderer=renderer) as world:
            floor = world.load_floor()
            table = world.load_urdf(fm.urdf_path, fixed=True)
            centres = np.c_[rng.uniform(-0.3, 0.3, (8, 2)), np.full(8, 0.725)]
            bodies = np.array([world.load_urdf(cube.urdf_path, make_transform(np.eye(3), c), fixed=True)
                               for c in centres])
            seg_map = {floor: 1, table: 2, **{int(b): 3 + i for i, b in enumerate(bodies)}}
            render(world, T_cam, cfg.render, seg_map)  # warm-up (EGL context, shaders)
            result[f"render_{world.renderer_in_use}_cpu_s"] = _cpu(lambda: render(world, T_cam, cfg.render, seg_map),
                                                                    args.repeats)
            if renderer == "tiny":
                depth, _ = render(world, T_cam, cfg.render, seg_map)
                result["noise_cpu_s"] = _cpu(lambda: kinect_noise(depth, cfg.noise, rng), args.repeats)
                n = args.grasps
                inst = rng.integers(len(bodies), size=n)
                axis = np.tile([0.0, 1.0, 0.0], (n, 1))
                mid = centres[inst] + rng.uniform(-0.02, 0.02, (n, 3))
                T = np.tile(np.eye(4), (n, 1, 1))
                T[:, :3, 3] = mid
                rec = GraspRecords(contacts=np.stack([mid - 0.025 * axis, mid + 0.025 * axis], axis=1), T_world_tcp=T,
                                   width=np.full(n, 0.05), success=rng.random(n) < 0.3, eps_fc=np.ones(n),
                                   instance=inst, grasp_index=np.arange(n), run_index=np.zeros(n, int),
                                   orientation_index=np.zeros(n, int), outcomes=np.zeros((n, 12), np.uint8))
                K = intrinsics(cfg.render)
                result["projection_cpu_s"] = _cpu(lambda: visible_grasps(rec, T_cam, K, depth, depth, bodies, world,
                                                                         cfg.projection), args.repeats)
                result["projection_grasps"] = n
    text = json.dumps(result, indent=1, sort_keys=True)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)
    egl = result.get("render_egl_cpu_s")
    print(f"scene views {cfg.render.width}x{cfg.render.height}: render tiny {result['render_tiny_cpu_s']:.3f} s"
          + (f", egl {egl:.3f} s" if egl is not None else ", egl unavailable")
          + f", noise {result['noise_cpu_s']:.3f} s, projection of {args.grasps} grasps "
          f"{result['projection_cpu_s']:.3f} s (CPU per view)")


if __name__ == "__main__":
    main()
