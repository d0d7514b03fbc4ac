"""World throughput: RGB-D 64x64 frames/s of step+render, 1 world and a batch of 16, vs MuJoCo mj_multiRay.

All on the static course, in one run, same poses. The last line printed is one JSON object.

    python benchmarks/world_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "2")

import numpy as np  # noqa: E402

from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.config import WorldConfig  # noqa: E402
from scannav.eval.scripted import RouteFollower  # noqa: E402
from scannav.sensors.camera import Camera  # noqa: E402
from scannav.world.course_yaml import load_course  # noqa: E402
from scannav.world.mjcf import MjRayCaster  # noqa: E402
from scannav.world.world import WorldBatch  # noqa: E402


def _actions(followers, world, rng):
    a = np.stack([f.act_pose(world.pos_world_m[i], world.yaw_rad[i]) for i, f in enumerate(followers)])
    return np.clip(a + rng.normal(0, 0.2, a.shape), -1, 1)


def measure_scannav(course, cfg, n, seconds, rng):
    """Frames/s of (step + render) for a batch of n drones flying the route (oracle + noise)."""
    world = WorldBatch(course, cfg, n)
    cam = Camera(course.geometry, cfg.camera)
    followers = [RouteFollower(course.route_m, cfg.flight) for _ in range(n)]
    acts = [_actions(followers, world, rng) for _ in range(64)]  # precomputed: measure the world, not the oracle
    for i in range(n):
        world.reset(i, course.start.region.center_m, course.start.yaw_rad, rng)
    world.step(acts[0])
    world.render(cam)  # warm-up / compile
    frames, k, poses = 0, 0, []
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        res = world.step(acts[k % len(acts)])
        world.render(cam)
        frames += n
        k += 1
        if len(poses) < 200:
            poses.append((world.pos_world_m[0].copy(), world.rot_world_body[0].copy(), world.mover_offsets_m()[0].copy()))
        for i in np.flatnonzero(res.crashed | res.out_of_bounds):
            world.reset(i, course.start.region.center_m, course.start.yaw_rad, rng)
    return frames / (time.perf_counter() - t0), poses


def measure_mujoco(course, cfg, poses, seconds):
    """Depth frames/s of mj_multiRay on the exported course at the same poses."""
    caster = MjRayCaster(course.geometry, cfg.camera)
    caster.render_depth(*poses[0])
    frames = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        caster.render_depth(*poses[frames % len(poses)])
        frames += 1
    return frames / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short run (under 30 s)")
    p.add_argument("--course", default="static")
    args = p.parse_args()
    seconds = 3.0 if args.quick else 15.0
    course = load_course(args.course)
    cfg = WorldConfig()
    rng = np.random.default_rng(0)
    fps_1, poses = measure_scannav(course, cfg, 1, seconds, rng)
    fps_16, _ = measure_scannav(course, cfg, 16, seconds, rng)
    mj = measure_mujoco(course, cfg, poses, seconds / 2)
    out = {
        "course": args.course,
        "primitives": int(course.geometry.n),
        "resolution": f"{cfg.camera.width_px}x{cfg.camera.height_px}",
        "fps_1": round(fps_1, 1),
        "fps_16": round(fps_16, 1),
        "mj_multiray_fps": round(mj, 1),
        "speedup_vs_mj_multiray": round(max(fps_1, fps_16) / mj, 1),
        "speedup_1_vs_mj_multiray": round(fps_1 / mj, 1),
        "cpu_count": os.cpu_count(),
        "machine": cpu_model(),
        "seconds_per_measurement": seconds,
    }
    print(f"scannav step+render  1 world : {fps_1:10.0f} frames/s")
    print(f"scannav step+render 16 worlds: {fps_16:10.0f} frames/s")
    print(f"mujoco mj_multiRay  (depth)  : {mj:10.0f} frames/s")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
