"""The policies shipped in the package (issue 7): they load, fit their envs, and really fly.

These test the shipped weights themselves, so a retrained or damaged file that
no longer navigates fails here, not in a user's demo.

Every name in ``scannav.policies.NAMES`` is shipped: a lost or broken file fails.
"""

import numpy as np
import pytest

from scannav.agent.inference import load_policy
from scannav.eval.evaluate import evaluate, make_eval_env, policy_env_config
from scannav.policies import NAMES, shipped_policy_path
from scannav.reproduce.ship import MAX_POLICY_BYTES


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_every_shipped_policy_has_a_flight_bar():
    assert set(FLIGHT_BARS) == set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_shipped_policy_loads_in_both_formats(name):
    pt, onnx = shipped_policy_path(name, "pt"), shipped_policy_path(name, "onnx")
    assert pt.stat().st_size <= MAX_POLICY_BYTES and onnx.stat().st_size <= MAX_POLICY_BYTES
    pol, pol_onnx = load_policy(pt), load_policy(onnx)
    assert pol.run_config["course"] == name and pol.spec.keys == ("rgb", "depth")
    env = make_eval_env(name, policy_env_config(pol, None, None))
    pol.check_compatible(env.observation_space)
    obs, _ = env.reset(seed=0)
    batch = {k: v[None] for k, v in obs.items()}
    np.testing.assert_allclose(pol_onnx.act_batch(batch), pol.act_batch(batch), atol=1e-5)
    assert pol.counters["global_step"] > 0


FLIGHT_BARS = {"static": (10, 0.8), "dynamic": (20, 0.7)}
"""(episodes from the course start, minimum success rate) per shipped policy. Static: issue 7's
8 of 10 (it flies 10 of 10). Dynamic: 92 % in Table 1, but 16 of the first 20 seeds, so 20
episodes and a bar of 14 leave a margin of two episodes for last-bit differences between CPUs
(a flight is chaotic enough that one rounding difference can change its outcome).

Measured on both CPUs (issue 13), seeds 0-99 in blocks of 20: Intel Xeon (AVX-512) static 20/20
on seeds 0-19, dynamic 16/20 on seeds 0-19 and 92/100; AMD EPYC (AVX2) static 20/20, dynamic
17 / 19 / 20 / 18 / 19 of 20 (93/100). The outcomes of single episodes differ between the CPUs but
the rate does not: at 92-93 % a block of 20 falls below 14 with a binomial probability of about
0.5 %, and no measured block came within two episodes of the bar."""


@pytest.mark.parametrize("name", NAMES)
def test_shipped_policy_flies_its_course(name):
    """Issue 7: a short evaluation from the course start really navigates, and no success includes a
    ground-truth collision."""
    episodes, bar = FLIGHT_BARS[name]
    pol = load_policy(shipped_policy_path(name))
    env = make_eval_env(name, policy_env_config(pol, None, None))
    result, _ = evaluate(env, pol.policy_fn(), episodes=episodes, seed=0, controller=name)
    assert result.success_rate >= bar, f"shipped {name} policy: {result.success_rate:.0%} success from the start"
    assert not any(e["success"] and e["crash"] for e in result.per_episode)
