"""The policies shipped in the package (issues 7, 14, 17): they load, fit their envs, and really fly.

These test the shipped weights themselves, so a retrained or damaged file that
no longer navigates fails here, not in a user's demo.

Every name in ``scannav.policies.NAMES`` is shipped: a lost or broken file fails.
"""

import numpy as np
import pytest

from scannav.agent.inference import load_policy
from scannav.env.procgen_env import TEST_SEED_BASE
from scannav.eval.episodes import fly_episode
from scannav.eval.evaluate import evaluate, make_eval_env, policy_env_config
from scannav.policies import NAMES, shipped_policy_path
from scannav.reproduce.ship import MAX_POLICY_BYTES
from scannav.world.procgen import generate_course

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TRAINED_ON = {"static": "static", "dynamic": "dynamic", "general": "procgen", "navigator": "procgen"}
"""The ``course`` of each shipped policy's run config."""
GOAL_INPUT = {"static": False, "dynamic": False, "general": False, "navigator": True}
"""Whether the policy reads the goal vector (issue 17); the paper's inputs are RGB-D only."""


def _home_env(name, cfg):
    """The env a policy is checked against: its training course, or the first generated test course."""
    if TRAINED_ON[name] == "procgen":
        return make_eval_env(generate_course(TEST_SEED_BASE, 0.5), cfg)
    return make_eval_env(name, cfg)


def test_every_shipped_policy_has_a_flight_bar():
    assert set(FLIGHT_BARS) == set(NAMES) <= set(TRAINED_ON)


@pytest.mark.parametrize("name", NAMES)
def test_shipped_policy_loads_in_both_formats(name):
    pt, onnx = shipped_policy_path(name, "pt"), shipped_policy_path(name, "onnx")
    assert pt.stat().st_size <= MAX_POLICY_BYTES and onnx.stat().st_size <= MAX_POLICY_BYTES
    pol, pol_onnx = load_policy(pt), load_policy(onnx)
    assert pol.run_config["course"] == TRAINED_ON[name] and pol.spec.keys == ("rgb", "depth")
    assert pol.spec.has_goal == GOAL_INPUT[name] == pol_onnx.spec.has_goal
    env = _home_env(name, policy_env_config(pol, None, None))
    pol.check_compatible(env.observation_space)
    obs, _ = env.reset(seed=0)
    batch = {k: v[None] for k, v in obs.items()}
    np.testing.assert_allclose(pol_onnx.act_batch(batch), pol.act_batch(batch), atol=1e-5)
    assert pol.counters["global_step"] > 0
    if GOAL_INPUT[name]:  # the navigator flies one fixed spacing, the 2.5 m the README and env card give
        goal = policy_env_config(pol, None, None).goal
        assert (goal.waypoint_spacing_m, goal.waypoint_spacing_max_m) == (2.5, None)


FLIGHT_BARS = {"static": [("static", 10, 0.8)], "dynamic": [("dynamic", 20, 0.7)],
               "general": [("procgen", 40, 0.45), ("static", 20, 0.5)],
               "navigator": [("procgen", 40, 0.55), ("static", 20, 0.8), ("dynamic", 20, 0.05)]}
"""Per shipped policy: (course, episodes from the course start, minimum success rate) rows; the course
"procgen" means that many generated test courses at difficulty 0.5 (generator seeds from TEST_SEED_BASE,
never trained on), one episode each.

Static: issue 7's 8 of 10 (it flies 10 of 10). Dynamic: 92 % in Table 1, but 16 of the first 20 seeds, so
20 episodes and a bar of 14 leave a margin of two episodes for last-bit differences between CPUs (a flight
is chaotic enough that one rounding difference can change its outcome).

Measured on both CPUs (issue 13), seeds 0-99 in blocks of 20: Intel Xeon (AVX-512) static 20/20 on seeds
0-19, dynamic 16/20 on seeds 0-19 and 92/100; AMD EPYC (AVX2) static 20/20, dynamic 17 / 19 / 20 / 18 / 19
of 20 (93/100). The outcomes of single episodes differ between the CPUs but the rate does not: at 92-93 % a
block of 20 falls below 14 with a binomial probability of about 0.5 %, and no measured block came within two
episodes of the bar.

General and navigator are snapshots of runs still training (issues 14 and 17 stay open: their targets are
far off), and their bars are regression bars, not the issues' targets: an untrained or broken policy scores
0 on every row. Measured on AMD EPYC (AVX2), and with other kernels (ONEDNN_MAX_CPU_ISA=SSE41,
MKL_ENABLE_INSTRUCTIONS=SSE4_2, NUMBA_CPU_NAME=generic; Intel was not available), in blocks of 10.
General (general-door70 checkpoint 42, shipped 2026-12-24, thirteenth session) on test courses 6 / 9 / 5 / 7
(27/40) as ONNX with both kernel sets, 7 / 10 / 5 / 7 (29/40) as .pt with the default ones and 5 / 9 / 5 / 7
(26/40) with the other kernels: the bar of 18/40 fails for a policy at 65 % with a binomial probability of
about 0.3 % (70-72 % at d=0.5 on 100 validation courses; the general shipped before, general-bb1's 27, flew
24/40); on static (seeds 0-19) 19/20 as ONNX and as .pt with both kernel sets (88-90 % on 50 validation
episodes): the bar of 10/20 fails at 75 % with a probability of about 0.4 %; dynamic 0/20 with all (no row:
issue 14 asks for 8 of 10).
Navigator (navigator-fs5 checkpoint 51, shipped 2026-12-25, eighteenth session: two stacked frames, trained on
repainted courses too; its env config flies the route every 2.5 m) on test courses 10 / 8 / 9 / 7 (34/40) as ONNX
with both kernel sets, 10 / 9 / 8 / 7 (34/40) as .pt and 10 / 8 / 8 / 7 (33/40) as .pt with the other kernels:
the bar of 22/40 fails for a policy at 75 % with a binomial probability of about 0.2 % (90-92 % at d=0.5 on 100
and 200 validation courses; the navigator shipped before, navigator-rc3's 9, flew 35/40). On static (seeds 0-19)
20/20 with both kernel sets and as .pt (100 % on 50 and 100 validation episodes): the bar of 16/20 fails at 95 %
with a probability of about 0.3 %. On dynamic 9/20 as ONNX with both kernel sets, 6/20 and 5/20 as .pt (35-38 %
on 50 and 100 validation episodes): the bar of 1/20 fails at 20 % with a probability of about 1 %."""


def _fly_row(pol, name, course, episodes):
    cfg = policy_env_config(pol, None, None)
    fn = pol.policy_fn()
    if course != "procgen":
        env = make_eval_env(course, cfg)
        result, _ = evaluate(env, fn, episodes=episodes, seed=0, controller=name)
        return result.success_rate, [e["success"] and e["crash"] for e in result.per_episode]
    wins, contact = 0, []
    for k in range(episodes):
        env = make_eval_env(generate_course(TEST_SEED_BASE + k, 0.5), cfg)
        rec = fly_episode(env, fn, seed=k)
        wins += rec.success
        contact.append(rec.success and rec.crash)
        env.close()
    return wins / episodes, contact


@pytest.mark.parametrize("name", NAMES)
def test_shipped_policy_flies_its_courses(name):
    """A short evaluation from the course start really navigates, and no success includes a ground-truth
    collision (issues 7, 14, 17)."""
    pol = load_policy(shipped_policy_path(name))
    for course, episodes, bar in FLIGHT_BARS[name]:
        rate, contact = _fly_row(pol, name, course, episodes)
        assert rate >= bar, f"shipped {name} policy on {course}: {rate:.0%} success from the start (bar {bar:.0%})"
        assert not any(contact), f"shipped {name} policy on {course}: a success with ground-truth contact"
