"""The batched procgen vector env (env/multi_course.py) against the per-env path it replaced.

Independent truth: ``_PerEnvTask`` below is the per-env implementation as it was (one
``TaskBatch.score`` and one ``Camera.render`` per sub-env, a new TaskBatch at every course change).
Both run the same seeds and actions; every observation, reward, termination, info entry and the
checkpoint must be equal bit for bit, and a checkpoint of either must resume in the other.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from scannav.env import rewards as R
from scannav.env.config import EnvConfig
from scannav.env.core import StepOut
from scannav.env.goal import GOAL_KEY
from scannav.env.multi_course import MultiCourseTask
from scannav.env.multi_render import MultiCourseRenderer
from scannav.env.procgen_env import ProcgenEnvConfig, ProcgenVectorEnv
from scannav.sensors.camera import Camera
from scannav.world.procgen import generate_course
from scannav.world.route import Route, RouteStack


class _PerEnvTask(MultiCourseTask):
    """The per-env reference: each sub-env scored and rendered alone, a fresh TaskBatch per course change."""

    def _take_task(self, spec):
        return self._new_task(spec)

    def render_frames(self, idx=None):
        sel = np.arange(self.n) if idx is None else np.asarray(idx, dtype=np.int64)
        if len(sel) == 0:
            return
        for i in sel:
            w = self.tasks[i].world
            f = self.tasks[i].camera.render(w.pos_world_m.copy(), w.rot_world_body.copy(), w.mover_offsets_m())
            self.depth_m[i], self.rgb[i] = f.depth_m[0], f.rgb[0]
        cfgs = [self.noise[i] for i in sel]
        if any(c.enabled for c in cfgs):
            from scannav.env.noise import apply_noise_frames
            d, c = apply_noise_frames(self.depth_m[sel], self.rgb[sel], cfgs, self._pix_rng,
                                      max_range_m=self.cfg.world.camera.max_range_m)
            self.depth_m[sel], self.rgb[sel] = d, c

    def _score(self, res, coll, dist):
        outs = [t.score(r, coll[i:i + 1], dist[i:i + 1]) for i, (t, r) in enumerate(zip(self.tasks, res))]
        cat = lambda name: np.concatenate([getattr(o, name) for o in outs])  # noqa: E731
        return StepOut(cat("reward"), cat("terminated"), cat("truncated"),
                       {k: np.concatenate([o.terms[k] for o in outs]) for k in R.TERMS},
                       coll, cat("crash"), cat("success"), dist)


def _reference_env(n, cfg, pcfg):
    env = ProcgenVectorEnv(n, cfg, pcfg)
    env.task = _PerEnvTask(env.cfg, env.procgen, n)
    return env


def _flat(x, out):
    """Every array of a (nested) output, in a fixed order."""
    if isinstance(x, dict):
        for k in sorted(x):
            out.append(k)
            _flat(x[k], out)
    elif isinstance(x, (list, tuple)):
        for v in x:
            _flat(v, out)
    else:
        out.append(x)
    return out


def _assert_same(a, b):
    fa, fb = _flat(a, []), _flat(b, [])
    assert len(fa) == len(fb)
    for x, y in zip(fa, fb):
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape
            if x.dtype == object:
                assert x.tolist() == y.tolist()
            else:
                assert x.tobytes() == y.tobytes()
        else:
            assert x == y or (isinstance(x, float) and np.isnan(x) and np.isnan(y))


CASES = {
    "plain": (EnvConfig(obs_mode="rgbd"), ProcgenEnvConfig(pool_size=6, refresh_every_episodes=4)),
    "goal_mix_noise": (EnvConfig(obs_mode="rgbd", goal_obs=True),
                       ProcgenEnvConfig(pool_size=4, refresh_every_episodes=2, goal_anywhere_prob=0.4,
                                        noise_randomisation=True, mix_courses=("dynamic",), mix_prob=0.2,
                                        curriculum=True, curriculum_window=5)),
    "frame_stack": (EnvConfig(obs_mode="rgbd", frame_stack=2),
                    ProcgenEnvConfig(pool_size=4, refresh_every_episodes=3, noise_randomisation=True)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_batched_path_equals_the_per_env_path_and_checkpoints_cross_load(case):
    cfg, pcfg = CASES[case]
    n, steps = 8, 160
    fast, ref = ProcgenVectorEnv(n, cfg, pcfg), _reference_env(n, cfg, pcfg)
    rng = np.random.default_rng(11)
    acts = rng.uniform(-1, 1, (steps, n, 3))
    acts[..., 0] = np.abs(acts[..., 0])  # mostly forward: episodes end in every way, courses change often
    _assert_same(fast.reset(seed=3), ref.reset(seed=3))
    ends = 0
    for k in range(steps):
        if k == steps // 2:  # checkpoints: equal, and each resumes in the other kind
            sf, sr = fast.state_dict(), ref.state_dict()
            _assert_same(sf, sr)
            fast2, ref2 = ProcgenVectorEnv(n, cfg, pcfg), _reference_env(n, cfg, pcfg)
            fast2.load_state_dict(copy.deepcopy(sr))
            ref2.load_state_dict(copy.deepcopy(sf))
        a, b = fast.step(acts[k]), ref.step(acts[k])
        _assert_same(a, b)
        ends += int((a[2] | a[3]).sum())
        if k >= steps // 2:
            _assert_same(fast2.step(acts[k]), a)
            _assert_same(ref2.step(acts[k]), a)
    assert ends > 2 * n  # many resets, so many course changes were exercised
    if cfg.goal_obs:
        assert GOAL_KEY in a[0]
    if cfg.frame_stack > 1:
        assert a[0]["rgb"].shape[-1] == 3 * cfg.frame_stack and "frame_stack" in sf


def test_route_stack_rows_equal_each_route():
    courses = [generate_course(s, d) for s, d in ((1, 0.0), (2, 0.5), (3, 1.0), (4, 0.8))]
    routes = [Route(c.route_m) for c in courses]
    stack, rng = RouteStack(5), np.random.default_rng(0)
    for rep in range(60):
        for i in range(5) if rep == 0 else rng.choice(5, 2):
            stack.set(int(i), routes[int(rng.integers(len(routes)))])
        pos = np.stack([r.point_at(rng.uniform(0, r.length_m)) for r in stack.routes])
        pos += rng.normal(0, [0.01, 0.3, 2.0][rep % 3], pos.shape)
        s, d = stack.project_with_distance(pos)
        for j, r in enumerate(stack.routes):
            s1, d1 = r.project_with_distance(pos[j:j + 1])
            assert s1[0].tobytes() == s[j].tobytes() and d1[0].tobytes() == d[j].tobytes()


def test_multi_course_renderer_equals_camera_render():
    cam_cfg = EnvConfig().world.camera
    courses = [generate_course(s, 0.7) for s in (5, 6, 7)]
    cams = [Camera(c.geometry, cam_cfg) for c in courses]
    env = ProcgenVectorEnv(3, EnvConfig(), ProcgenEnvConfig(pool_size=2))
    env.reset(seed=0)
    r = MultiCourseRenderer(3)
    for i, c in enumerate(cams):
        r.set(i, c)
    pos = np.stack([c.start.region.center_m for c in courses]) + [[0.5, 0.2, 0.1], [0.0, 0.0, 0.0], [1.0, -0.3, 0.2]]
    rot = env.task.world.rot_world_body.copy()
    depth, rgb = np.empty((3, cam_cfg.height_px, cam_cfg.width_px), np.float32), \
        np.empty((3, cam_cfg.height_px, cam_cfg.width_px, 3), np.uint8)
    r.render(np.arange(3), pos, rot, np.zeros((3, 1, 3)), depth, rgb)
    for i, c in enumerate(cams):
        f = c.render(pos[i:i + 1], rot[i:i + 1])
        assert f.depth_m[0].tobytes() == depth[i].tobytes() and f.rgb[0].tobytes() == rgb[i].tobytes()
    with pytest.raises(ValueError, match="drone 1"):
        bad = pos.copy()
        bad[1, 0] = np.nan
        r.render(np.arange(3), bad, rot, np.zeros((3, 1, 3)), depth, rgb)

