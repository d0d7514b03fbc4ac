"""The policies shipped in the package (issue 7): they load, fit their envs, and really fly.

These test the shipped weights themselves, so a retrained or damaged file that
no longer navigates fails here, not in a user's demo.

``REQUIRED`` lists the policies that are shipped: a lost or broken file fails.
A policy not shipped yet (issue 7 is open for it) skips; once it is shipped with
``scannav ship RUN --as NAME``, add it to ``REQUIRED``.
"""

import numpy as np
import pytest

from scannav.agent.inference import load_policy
from scannav.eval.evaluate import evaluate, make_eval_env, policy_env_config
from scannav.policies import NAMES, available, shipped_policy_path
from scannav.ship import MAX_POLICY_BYTES


REQUIRED = ("static", "dynamic")
"""Shipped policies: their absence is a failure."""

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _need(name: str) -> None:
    if name not in REQUIRED and name not in available():
        pytest.skip(f"no {name} policy shipped yet (issue 7 open)")


def test_required_policies_are_known_names():
    assert set(REQUIRED) <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_shipped_policy_loads_in_both_formats(name):
    _need(name)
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


@pytest.mark.parametrize("name", NAMES)
def test_shipped_policy_flies_its_course(name):
    """Issue 7: a 10-episode evaluation from the course start succeeds at least 8 times (static; the
    dynamic policy scored 92.5 % on 200 validation episodes, so 8 of 10 is a bar it clears, not a
    coin toss), and no success includes a ground-truth collision."""
    _need(name)
    pol = load_policy(shipped_policy_path(name))
    env = make_eval_env(name, policy_env_config(pol, None, None))
    result, _ = evaluate(env, pol.policy_fn(), episodes=10, seed=0, controller=name)
    assert result.success_rate >= 0.8, f"shipped {name} policy: {result.success_rate:.0%} success from the start"
    assert not any(e["success"] and e["crash"] for e in result.per_episode)
