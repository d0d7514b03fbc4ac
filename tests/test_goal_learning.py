"""Learning test of issue 17: with a goal input, PPO learns what no goal-blind policy can.

Two small courses, written here in the course format, are the same empty 9 m x 8 m room with an H sign
at each far corner; only the goal box differs: at the left sign on one, at the right sign on the other.
Each training episode flies one of them, drawn at random (a procgen vector env whose course stream holds
just these two, ``mix_prob`` 1). From the start the two courses look the same, pixel for pixel (checked
below), so a goal-blind deterministic policy flies the same path on both and succeeds on at most one:
at most 50% over the two (by construction, not by measurement). The navigator's goal vector, pointing
along each course's route, tells them apart.

Budget and margin, measured on a 2-core AMD EPYC (AVX2), success from the start on 10 + 10 episodes,
depth 32x32, a small network, 8 envs x 64 steps per update, for training seeds 0 / 1 / 2:
    after 8 updates 0.50 / 0.50 / 0.50;  16: 1.00 / 1.00 / 0.55;  24: 1.00 / 1.00 / 1.00.
With other kernels (ONEDNN_MAX_CPU_ISA=SSE41, MKL_ENABLE_INSTRUCTIONS=SSE4_2, NUMBA_CPU_NAME=generic),
seed 0: 1.00 after 32 updates. The budget is 32 updates (8 past the slowest seed's) and the bar 0.85,
far above the goal-blind ceiling of 0.5; the untrained policy scores 0.00. A goal-blind run of the same
budget (seed 0) scored 0.0 / 0.2 after 8 updates and 0.0 / 0.9 after 24: one side only, as it must.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from scannav.agent.config import NetworkConfig, PPOConfig, TrainConfig
from scannav.agent.inference import LoadedPolicy, random_init_policy, spec_from_space
from scannav.agent.trainer import Trainer
from scannav.config import CameraConfig, WorldConfig
from scannav.env.config import EnvConfig
from scannav.env.goal import GoalConfig
from scannav.env.procgen_env import ProcgenVectorEnv
from scannav.env.procgen_stream import ProcgenEnvConfig
from scannav.env.scan_env import ScanNavEnv
from scannav.env.starts import StartConfig
from scannav.eval.evaluate import evaluate

UPDATES = 32
EPISODES = 10  # per course
BAR = 0.85

FORK = """\
name: fork_{side}
description: An empty 9 m x 8 m room with an H sign at each far corner; the goal box is at the {side} one.
bounds: {{lo: [0.0, -4.0, 0.0], hi: [9.0, 4.0, 3.0]}}
elements:
  - {{type: floor, name: floor}}
  - {{type: boundary_walls, name: room_walls}}
  - {{type: sign, name: sign_left, center: [8.95, 2.5, 1.5], width: 1.2, height: 1.0, thickness: 0.1}}
  - {{type: sign, name: sign_right, center: [8.95, -2.5, 1.5], width: 1.2, height: 1.0, thickness: 0.1}}
areas:
  - {{name: area1, lo: [0.0, -4.0, 0.0], hi: [4.5, 4.0, 3.0]}}
  - {{name: area2, lo: [4.5, -4.0, 0.0], hi: [9.0, 4.0, 3.0]}}
start: {{lo: [0.9, -0.1, 1.4], hi: [1.1, 0.1, 1.6], yaw_deg: 0}}
goal: {{lo: [6.9, {y_lo}, 0.9], hi: [8.3, {y_hi}, 2.1]}}
route:
  - [1.0, 0.0, 1.5]
  - [3.5, 0.0, 1.5]
  - [7.6, {y}, 1.5]
"""


@pytest.fixture
def forks(tmp_path):
    paths = []
    for side, y in (("left", 2.5), ("right", -2.5)):
        p = tmp_path / f"fork_{side}.yaml"
        p.write_text(FORK.format(side=side, y=y, y_lo=round(y - 0.7, 2), y_hi=round(y + 0.7, 2)))
        paths.append(str(p))
    return tuple(paths)


def _config(goal_obs: bool) -> EnvConfig:
    return EnvConfig(obs_mode="depth", goal_obs=goal_obs, goal=GoalConfig(waypoint_spacing_m=2.0), max_steps=40,
                     world=WorldConfig(camera=CameraConfig(width_px=32, height_px=32)))


def _success_from_start(policy, courses, cfg: EnvConfig) -> float:
    rates = []
    for c in courses:
        env = ScanNavEnv(c, config=replace(cfg, start=StartConfig(mode="D")))
        result, _ = evaluate(env, policy.policy_fn(), episodes=EPISODES, seed=500)
        rates.append(result.success_rate)
    return float(np.mean(rates))


def test_the_two_courses_look_the_same_from_the_start(forks):
    """The premise of the goal-blind ceiling: same start pose and same images on both courses."""
    a, b = (ScanNavEnv(c, config=replace(_config(False), start=StartConfig(mode="D"))) for c in forks)
    for seed in range(5):
        oa, ia = a.reset(seed=seed)
        ob, ib = b.reset(seed=seed)
        np.testing.assert_array_equal(oa["depth"], ob["depth"])
        np.testing.assert_array_equal(ia["pos_world_m"], ib["pos_world_m"])
    assert a.course.goal.region != b.course.goal.region


@pytest.mark.slow
def test_goal_conditioned_ppo_flies_to_the_side_its_goal_names(forks):
    torch.set_num_threads(1)
    cfg = _config(True)
    venv = ProcgenVectorEnv(8, cfg, ProcgenEnvConfig(pool_size=0, mix_courses=forks, mix_prob=1.0))
    tc = TrainConfig(seed=0, total_env_steps=UPDATES * 8 * 64, torch_threads=1, checkpoint_every_updates=0,
                     ppo=PPOConfig(horizon_steps=64),
                     network=NetworkConfig(conv1_channels=8, conv2_channels=16, hidden_units=64))
    trainer = Trainer(venv, tc)
    spec = spec_from_space(venv.single_observation_space)
    untrained = _success_from_start(
        random_init_policy(venv.single_observation_space, venv.single_action_space, seed=0, network=tc.network),
        forks, cfg)
    trainer.train()
    trained = _success_from_start(LoadedPolicy(trainer.model.eval(), spec, "trained", "trained"), forks, cfg)
    print(f"fork success from the start: untrained {untrained:.0%}, goal-conditioned {trained:.0%} "
          f"after {trainer.global_step} steps (goal-blind ceiling 50%)")
    assert untrained <= 0.3
    assert trained >= BAR
