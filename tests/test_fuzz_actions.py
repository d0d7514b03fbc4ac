"""The action/reset contract of ScanNavEnv and ScanNavVectorEnv, through the core of benchmarks/fuzz_actions.py.

The fuzzer (see its docstring) runs here on a few thousand actions over the
static, dynamic and unknown courses, single and vector envs: valid actions in
every accepted form never raise and give in-space observations, finite rewards
and poses, bit-identical to a twin env fed canonical float64 actions; invalid
actions and resets raise ValueError naming the problem and change nothing. A
mutation test checks that the fuzzer does fail when validation is lax, and a
table pins which inputs are accepted (documented in ``ScanNavEnv``'s docstring).
"""

from __future__ import annotations

import decimal
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from scannav.env import scan_env, vector_env
from scannav.env.scan_env import ScanNavEnv
from scannav.env.vector_env import ScanNavVectorEnv
from scannav.world.world import as_real_array

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "fuzz_actions.py"


@pytest.fixture(scope="module")
def fz():
    spec = importlib.util.spec_from_file_location("fuzz_actions", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_actions"] = mod  # dataclasses need the module registered
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("fuzz_actions", None)


def test_fuzz_core_finds_no_problems(fz):
    res = fz.fuzz(3000, seed=13, log=None)
    assert res["problems"] == 0, res["problem_samples"]
    assert res["steps"] > 2000 and res["rejected"] > 100
    labels = res["labels"]
    for prefix in ("valid/", "invalid/", "nonfinite/", "reset/", "bad_reset/"):
        assert any(k.startswith(prefix) for k in labels), prefix
    assert {s["course"] for s in res["streams"]} == {"static", "dynamic", "unknown"}
    assert {s["kind"] for s in res["streams"]} == {"single", "vector"}


@pytest.mark.filterwarnings("ignore::numpy.exceptions.ComplexWarning")
def test_fuzzer_fails_on_lax_validation(fz, monkeypatch):
    """With the old np.asarray(..., float64) check, strings, complex and bytes slip through: the fuzzer must say so."""

    def lax(a, shape, what="actions", check_finite=True):
        a = np.asarray(a, dtype=np.float64)
        if a.shape != shape:
            raise ValueError(f"{what} must have shape {shape}")
        return a

    monkeypatch.setattr(scan_env, "as_real_array", lax)
    monkeypatch.setattr(vector_env, "as_real_array", lax)
    res = fz.fuzz(400, seed=1, courses=("static",), log=None)
    assert res["problems"] > 0
    assert any("accepted" in p or "instead of ValueError" in p for p in res["problem_samples"])


ACCEPTED = {
    "float64": np.array([0.5, -0.2, 0.1]),
    "float32": np.array([0.5, -0.2, 0.1], dtype=np.float32),
    "int8": np.array([1, 0, -1], dtype=np.int8),
    "bool": np.array([True, False, True]),
    "list": [0.5, -0.2, 0.1],
    "tuple": (1, 0.0, False),
    "numpy scalars": [np.float32(0.5), np.int64(0), np.float64(0.1)],
    "object array of numbers": np.array([0.5, 2, True], dtype=object),
    "big Python int": [10**30, 0, 0],
    "huge float": [1e308, -1e308, 5e-324],
    "strided view": np.zeros((3, 2))[:, 1],
}
REJECTED = {
    "NaN": ([np.nan, 0, 0], "NaN or inf"),
    "inf": (np.array([0, -np.inf, 0], dtype=np.float32), "NaN or inf"),
    "shape (1, 3)": (np.zeros((1, 3)), "shape"),
    "shape (2,)": ([0.1, 0.2], "shape"),
    "scalar": (0.5, "shape"),
    "complex, zero imaginary part": (np.zeros(3, dtype=complex), "real numbers"),
    "string numbers": (["0.5", "0", "0"], "real numbers"),
    "string": ("0.5 0 0", "real numbers"),
    "bytes": (np.zeros(3, dtype="S4"), "real numbers"),
    "datetime": (np.zeros(3, dtype="datetime64[s]"), "real numbers"),
    "None": (None, "real numbers"),
    "dict": ({"gas": 1.0}, "real numbers"),
    "set": ({0.1, 0.2, 0.3}, "real numbers"),
    "object array with None": (np.array([0.1, None, 0.2], dtype=object), "real numbers"),
    "Decimal": ([decimal.Decimal("0.5"), 0.0, 0.0], "real numbers"),
    "ragged": ([0.1, [0.2, 0.3]], "rectangular"),
    "beyond float64": ([10**400, 0, 0], "float64 range"),
}


@pytest.mark.parametrize("name", sorted(ACCEPTED))
def test_accepted_actions(name):
    a = as_real_array(ACCEPTED[name], (3,), "action")
    assert a.dtype == np.float64 and a.shape == (3,) and a.flags.c_contiguous
    np.testing.assert_array_equal(a, np.array(ACCEPTED[name], dtype=np.float64))


@pytest.mark.parametrize("name", sorted(REJECTED))
def test_rejected_actions(name):
    value, msg = REJECTED[name]
    with pytest.raises(ValueError, match=msg) as e:
        as_real_array(value, (3,), "action")
    assert str(e.value).startswith("action")


def test_bad_reset_changes_nothing_even_with_a_seed():
    """Options are validated before the seed is applied (it used to reseed, then raise)."""
    env = ScanNavEnv("tiny")
    env.reset(seed=0)
    before = env.task.state_dict()
    gym_rng = env.np_random.bit_generator.state
    for options in ({"start_pos_world_m": [np.nan, 0, 1]}, {"start_yaw_rad": 0.5}, {"bogus": 1}, [("a", 1)],
                    {"start_pos_world_m": [1e6, 0, 1]}, {"start_pos_world_m": [1, 0, 1], "start_yaw_rad": "east"}):
        with pytest.raises(ValueError, match="options"):
            env.reset(seed=123, options=options)
    after = env.task.state_dict()
    assert after["rngs"] == before["rngs"] and env.np_random.bit_generator.state == gym_rng
    assert np.array_equal(after["world"]["pos_world_m"], before["world"]["pos_world_m"])


def test_vector_bad_seed_list_reseeds_no_env():
    """A seed list with one bad entry used to reseed the envs before it, then raise TypeError or ValueError."""
    venv = ScanNavVectorEnv("tiny", num_envs=3)
    venv.reset(seed=0)
    before = [r.bit_generator.state for r in venv.task.rngs]
    for seed in ([5, 6, -1], [5, 6, 2.5], [5, 6], 1.5, -2, "0"):
        with pytest.raises(ValueError, match="seed"):
            venv.reset(seed=seed)
    for options in ({"reset_mask": [True] * 3}, "x"):
        with pytest.raises(ValueError, match="options"):
            venv.reset(options=options)
    assert [r.bit_generator.state for r in venv.task.rngs] == before
    venv.reset(seed=[1, None, np.int64(3)])  # None entries and numpy ints are fine
