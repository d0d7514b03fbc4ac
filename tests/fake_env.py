"""A tiny test-only env that follows the scannav env contract: "fly forward to the goal, keep your height".

Description:
    The drone sits on a 1-D corridor at ``x_m`` with a height error ``z_m``. Gas
    moves it forward, elevation changes ``z_m`` (plus noise), rotation does
    nothing. Reaching ``goal_x_m`` is a success; ``|z_m| > 1`` is a crash.

Observation Space:
    Dict with ``depth`` Box(0, max_range_m, (S, S, 1), float32) and/or ``rgb``
    Box(0, 255, (S, S, 3), uint8) by ``obs_mode``. Rows above the "horizon" row
    (which moves with ``z_m``) show the distance to the goal wall; rows below
    show a near floor, so both the progress and the height are observable.

Action Space:
    Box(-1, 1, (3,)): gas, rotation, elevation.

Rewards (``info["reward/<term>"]``):
    motivation = 0.1 · forward progress (m); area = +0.2 for each 2 m crossed;
    goal = +1 on success; collision = -1 on a crash.

Episode End:
    terminated on success or crash; truncated at ``max_steps``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class FlyForwardEnv(gym.Env):
    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, obs_mode: str = "depth", size_px: int = 16, max_range_m: float = 10.0,
                 goal_x_m: float = 10.0, max_steps: int = 30) -> None:
        if obs_mode not in ("depth", "rgb", "rgbd"):
            raise ValueError(f"obs_mode must be depth, rgb or rgbd, got {obs_mode!r}")
        self.obs_mode, self.size_px, self.max_range_m = obs_mode, size_px, max_range_m
        self.goal_x_m, self.max_steps = goal_x_m, max_steps
        sp: dict[str, spaces.Space] = {}
        if obs_mode in ("rgb", "rgbd"):
            sp["rgb"] = spaces.Box(0, 255, (size_px, size_px, 3), np.uint8)
        if obs_mode in ("depth", "rgbd"):
            sp["depth"] = spaces.Box(0.0, max_range_m, (size_px, size_px, 1), np.float32)
        self.observation_space = spaces.Dict(sp)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.x_m = self.z_m = 0.0
        self.t = 0
        self.start_kind = "D"

    # -- state hooks used by the resume test (a real env would expose the same idea)
    def get_state(self) -> dict[str, Any]:
        return {"x_m": self.x_m, "z_m": self.z_m, "t": self.t, "start_kind": self.start_kind,
                "rng": self.np_random.bit_generator.state}

    def set_state(self, state: dict[str, Any]) -> None:
        self.x_m, self.z_m, self.t = float(state["x_m"]), float(state["z_m"]), int(state["t"])
        self.start_kind = str(state["start_kind"])
        self.np_random.bit_generator.state = state["rng"]

    def _obs(self) -> dict[str, np.ndarray]:
        s = self.size_px
        horizon_row = int(np.clip(round((0.5 + 0.5 * self.z_m) * s), 0, s))
        dist = float(np.clip(self.goal_x_m - self.x_m, 0.0, self.max_range_m))
        depth = np.full((s, s, 1), 0.5, np.float32)
        depth[:horizon_row] = dist
        out: dict[str, np.ndarray] = {}
        if "rgb" in self.observation_space.spaces:
            rgb = np.zeros((s, s, 3), np.uint8)
            rgb[:horizon_row, :, 0] = int(255 * dist / self.max_range_m)
            rgb[horizon_row:, :, 1] = 200
            out["rgb"] = rgb
        if "depth" in self.observation_space.spaces:
            out["depth"] = depth
        return out

    def _info(self, **terms: float) -> dict[str, Any]:
        info: dict[str, Any] = {f"reward/{k}": 0.0 for k in ("collision", "area", "goal", "motivation")}
        info.update({f"reward/{k}": float(v) for k, v in terms.items()})
        info.update(success=False, crash=False, collision=False, start_kind=self.start_kind)
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self.start_kind = "D" if rng.random() < 0.5 else "RSP"
        self.x_m = 0.0 if self.start_kind == "D" else float(rng.uniform(0.0, 2.0))
        self.z_m = float(rng.uniform(-0.3, 0.3))
        self.t = 0
        return self._obs(), self._info()

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        x0 = self.x_m
        self.x_m += 0.25 * (a[0] + 1.0)
        self.z_m += 0.15 * a[2] + 0.05 * float(self.np_random.standard_normal())
        self.t += 1
        motivation = 0.1 * (self.x_m - x0)
        area = 0.2 * (int(self.x_m // 2) - int(x0 // 2))
        crash = abs(self.z_m) > 1.0
        success = (not crash) and self.x_m >= self.goal_x_m
        info = self._info(motivation=motivation, area=area, goal=1.0 if success else 0.0,
                          collision=-1.0 if crash else 0.0)
        info.update(success=success, crash=crash, collision=crash)
        reward = sum(info[f"reward/{k}"] for k in ("collision", "area", "goal", "motivation"))
        terminated = crash or success
        truncated = (not terminated) and self.t >= self.max_steps
        return self._obs(), float(reward), terminated, truncated, info


def make_envs(n: int = 4, **kw: Any):
    """SAME_STEP SyncVectorEnv of n FlyForwardEnvs."""
    from scannav.agent.rollout import make_vector_env

    return make_vector_env([lambda: FlyForwardEnv(**kw) for _ in range(n)])


def env_state_hooks(envs):
    """(extra_state_fn, load_extra_state_fn) that save/restore every sub-env exactly, plus a fake CSS table."""
    css = {"table": np.arange(6, dtype=np.float64).reshape(2, 3)}

    def extra() -> dict:
        return {"envs": [e.get_state() for e in envs.envs], "css_state": {k: v.copy() for k, v in css.items()}}

    def load(state: dict) -> bool:
        for e, s in zip(envs.envs, state["envs"]):
            e.set_state(s)
        css.update(state["css_state"])
        return True

    return extra, load, css
