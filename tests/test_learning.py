"""Learning threshold (issue 4): PPO from scratch reaches >= 85% success from the course start.

On the `tiny` course (a pillar and a half wall to steer around) with depth
observations, RSP+CSS starts and the default PPO settings: a few minutes of
training on 2 cores. The untrained policy (its mean action flies straight into
the pillar) is evaluated the same way and must score far below the bar, so the
test can fail. (`corridor` is no test: flying straight succeeds there.)

The verdict must not depend on the CPU (issue 13): seeded training is bit-identical on one machine,
not across AVX2 / AVX-512 / AMX kernels. With the old budget of 32 updates, seed 0 scored 0.80 on an
AMD EPYC (AVX2) against a bar of 0.90 that it passed on the Xeon it was written on: 32 updates sat on
the knee of the learning curve. Measured on a 2-core AMD EPYC, success from the start over the 20
test episodes for training seeds 0 / 1 / 2:
    after 24 updates 0.55 / 1.00 / 0.85;  32: 0.80 / 0.95 / 1.00;
    after 40 updates 0.95 / 1.00 / 1.00;  48: 1.00 / 1.00 / 1.00.
So the budget is now 48 updates and the bar 0.85: a CPU whose rounding turns seed 0 into any of the
measured seeds still clears it with >= 0.15 to spare, and even 8 fewer updates' worth of progress
(the 40-update column) clears it. The untrained policy scores 0.00 (bar <= 0.3).
"""

import numpy as np
import pytest
import torch

from scannav.agent.config import PPOConfig, TrainConfig
from scannav.agent.inference import LoadedPolicy, random_init_policy, spec_from_space
from scannav.agent.trainer import Trainer
from scannav.env.config import EnvConfig
from scannav.env.scan_env import ScanNavEnv
from scannav.env.starts import StartConfig
from scannav.env.vector_env import ScanNavVectorEnv
from scannav.eval.evaluate import evaluate

BUDGET_STEPS = 49_152  # 48 updates of 8 envs x 128 steps
EPISODES = 20


def _success_from_start(policy) -> float:
    env = ScanNavEnv("tiny", config=EnvConfig(obs_mode="depth", start=StartConfig(mode="D")))
    result, _ = evaluate(env, policy.policy_fn(), episodes=EPISODES, seed=123)
    return result.success_rate


@pytest.mark.slow
def test_ppo_learns_tiny_course_from_scratch():
    torch.set_num_threads(1)
    venv = ScanNavVectorEnv("tiny", num_envs=8, config=EnvConfig(obs_mode="depth", start=StartConfig(mode="CSS")))
    cfg = TrainConfig(seed=0, total_env_steps=BUDGET_STEPS, torch_threads=1, checkpoint_every_updates=0,
                      ppo=PPOConfig(horizon_steps=128))
    trainer = Trainer(venv, cfg)
    untrained = _success_from_start(random_init_policy(venv.single_observation_space, venv.single_action_space, seed=0))
    trainer.train()
    trained = LoadedPolicy(trainer.model.eval(), spec_from_space(venv.single_observation_space), "trained", "trained")
    success = _success_from_start(trained)
    print(f"tiny success from start: untrained {untrained:.0%}, trained {success:.0%} after {trainer.global_step} steps")
    assert untrained <= 0.3
    assert success >= 0.85
