"""Action and reset fuzzer: ScanNavEnv and ScanNavVectorEnv against malformed input, checked against a twin.

For each course (static, dynamic, unknown) and each env kind (one ``ScanNavEnv``,
one ``ScanNavVectorEnv`` of 4), a fuzzed env and its twin (same config, same
seed) are built. The fuzzed env gets a seeded random stream of

* valid actions in every form a Gymnasium user may pass: float64, float32,
  float16, longdouble, int and bool arrays, non-contiguous, Fortran-order,
  read-only and broadcast views, lists and tuples of Python or numpy numbers,
  object arrays of numbers, ``Box.sample()`` output; values in [-1, 1], out of
  range (clipped), huge (1e308, 10**30 as a Python int), -0.0 and subnormals;
* invalid actions: NaN, +-inf, values beyond float64 (10**400), the wrong shape,
  complex (even with a zero imaginary part), string, bytes, datetime and
  structured dtypes, object arrays and lists holding None, str, lists, dicts or
  complex numbers, ragged lists, and non-arrays (None, str, dict, set, a
  generator, a function);
* resets, valid (with or without a seed; options None, {} or a start pose
  inside the course bounds) and invalid (unknown keys, a non-dict, start poses
  that are NaN, out of bounds, of the wrong shape or type, a yaw without a
  position; negative, float or string seeds, seed lists of the wrong length
  or with one bad entry).

The twin gets only the valid calls, as canonical float64 arrays. Checks, every call:

* valid actions never raise; observations lie in the observation space
  (``info["final_obs"]`` too); rewards are finite floats; poses finite; info
  numbers finite (``obstacle_distance_m`` may be +inf, never NaN); an
  observation returned earlier is not changed by a later step;
* invalid calls raise ``ValueError`` (a bad ``ScanNavEnv`` seed: Gymnasium's own
  ``gymnasium.error.Error``) whose message names the problem, and change
  nothing: the env's full state (``task.state_dict()``, the Gymnasium RNG) equals
  the twin's right after the call, and the next valid step returns bit-identical
  obs, reward, flags and info (pose included) to the twin's.

Every valid step is compared with the twin bit for bit, not only those after a
bad call. The budget counts actions: one per env row of a valid step, one per
rejected action call. The last line printed is one JSON object with ``steps``
(valid env steps), ``rejected`` (rejected calls, actions and resets),
``problems`` (must be 0) and throughput figures.

    python benchmarks/fuzz_actions.py [--quick] [--actions N] [--seed S] [--courses static,dynamic,unknown]
"""

from __future__ import annotations

import argparse
import copy
import decimal
import json
import os
import struct
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

# One numba thread: on shared, loaded cores the 2-thread kernels run up to 10x slower (README, Benchmarks).
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402

from scannav.benchinfo import cpu_model  # noqa: E402
from scannav.env.config import EnvConfig  # noqa: E402
from scannav.env.noise import NoiseConfig  # noqa: E402
from scannav.env.scan_env import ScanNavEnv  # noqa: E402
from scannav.env.starts import StartConfig  # noqa: E402
from scannav.env.vector_env import ScanNavVectorEnv  # noqa: E402

COURSES = ("static", "dynamic", "unknown")
NUM_ENVS = 4
P_INVALID_ACTION = 0.06
P_BAD_RESET = 0.006
P_RESET = 0.006
MAX_PROBLEMS_KEPT = 20

# Env configs cycled over the (course, kind) streams: every start mode, obs mode, noise on and off,
# short and default step limits (short ones truncate, so resets happen often).
CONFIGS = (
    EnvConfig(),
    EnvConfig(obs_mode="depth", max_steps=40, start=StartConfig(mode="RSP"), noise=NoiseConfig(enabled=True)),
    EnvConfig(obs_mode="rgb", start=StartConfig(mode="D")),
    EnvConfig(max_steps=25, start=StartConfig(mode="CSS"), noise=NoiseConfig(enabled=True)),
    EnvConfig(obs_mode="depth", start=StartConfig(mode="D", d_fixed=True)),
    EnvConfig(max_steps=60, start=StartConfig(mode="RSP")),
)


# --------------------------------------------------------------------------- bit-exact comparison
def diff(a: Any, b: Any, path: str = "") -> str | None:
    """None if ``a`` and ``b`` are bit-identical (dtype, shape and bytes for arrays), else where they differ."""
    if isinstance(a, dict) or isinstance(b, dict):
        if not (isinstance(a, dict) and isinstance(b, dict)) or list(a) != list(b):
            return f"{path}: keys {sorted(a) if isinstance(a, dict) else type(a)} vs " \
                   f"{sorted(b) if isinstance(b, dict) else type(b)}"
        for k in a:
            d = diff(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        if type(a) is not type(b) or len(a) != len(b):
            return f"{path}: {type(a).__name__}[{len(a)}] vs {type(b).__name__}"
        for i, (x, y) in enumerate(zip(a, b)):
            d = diff(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    if type(a) is not type(b):
        return f"{path}: type {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, np.ndarray):
        if a.dtype != b.dtype or a.shape != b.shape:
            return f"{path}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
        if a.dtype.kind in "OUS":
            return None if a.tolist() == b.tolist() else f"{path}: values differ"
        return None if a.tobytes() == b.tobytes() else f"{path}: values differ"
    if isinstance(a, float):
        return None if struct.pack("d", a) == struct.pack("d", b) else f"{path}: {a!r} vs {b!r}"
    if isinstance(a, np.generic):
        return None if a.tobytes() == b.tobytes() else f"{path}: {a!r} vs {b!r}"
    return None if a == b else f"{path}: {a!r} vs {b!r}"


def copy_tree(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: copy_tree(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return x.copy()
    return x


# --------------------------------------------------------------------------- the generators
@dataclass
class Case:
    """One fuzzed call: what the env is given, and for a valid one the canonical float64 array the twin gets."""

    given: Any
    label: str
    canonical: np.ndarray | None = None
    expect: tuple[str, ...] = ()
    """For an invalid call: substrings of which the error message must contain one."""


def _base_values(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    r = rng.random()
    if r < 0.55:
        v = rng.uniform(-1, 1, shape)
        v[..., 0] = np.abs(v[..., 0]) if rng.random() < 0.5 else v[..., 0]  # often forward: longer episodes
    elif r < 0.75:
        v = rng.uniform(-4, 4, shape)  # out of range: clipped
    elif r < 0.9:
        specials = np.array([1e308, -1e308, 1e30, -1e30, 3.4e38, 5e-324, -5e-324, -0.0, 0.0, 1.0, -1.0, 1e-300])
        v = rng.choice(specials, shape)
    else:
        v = rng.integers(-3, 4, shape).astype(np.float64)
    return v


def _cast(v: np.ndarray, dtype) -> np.ndarray:
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return v.astype(dtype)


def _as_float64(x: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return np.array(x, dtype=np.float64, order="C")


def valid_or_nonfinite(rng: np.random.Generator, shape: tuple[int, ...], box: spaces.Box,
                       poison: bool) -> Case:
    """An action in one of the accepted representations; ``poison`` puts NaN/inf into it (then invalid)."""
    v = _base_values(rng, shape)
    if poison:
        m = rng.integers(1, 3)
        idx = tuple(rng.integers(0, s, m) for s in shape)
        v[idx] = rng.choice([np.nan, np.inf, -np.inf], len(idx[0]))
    reps = ("f64", "f32", "f16", "longdouble", "int", "bool", "strided", "fortran", "readonly", "broadcast",
            "list", "tuple", "list_np_scalars", "object_array", "mixed_list", "big_int_list", "box_sample")
    rep = reps[rng.integers(len(reps))]
    if poison and rep in ("int", "bool", "big_int_list", "box_sample", "mixed_list", "broadcast"):
        rep = "list"  # these cannot hold NaN/inf (or, broadcast, would drop it)
    if rep == "f64":
        given = v.copy()
    elif rep in ("f32", "f16", "longdouble"):
        given = _cast(v, {"f32": np.float32, "f16": np.float16, "longdouble": np.longdouble}[rep])
    elif rep == "int":
        given = _cast(np.clip(np.round(v), -5, 5), [np.int8, np.int32, np.int64, np.uint8][rng.integers(4)])
    elif rep == "bool":
        given = v > 0
    elif rep == "strided":
        big = np.zeros(shape + (2,))
        big[..., 1] = v
        given = big[..., 1]
    elif rep == "fortran":
        given = np.asfortranarray(v)
    elif rep == "readonly":
        given = v.copy()
        given.flags.writeable = False
    elif rep == "broadcast":
        given = np.broadcast_to(v.reshape(-1, 3)[0], shape)
    elif rep in ("list", "tuple"):
        given = v.tolist() if rep == "list" else (tuple(map(tuple, v.tolist())) if v.ndim == 2 else tuple(v.tolist()))
    elif rep == "list_np_scalars":
        arr = _cast(v, [np.float32, np.float64][rng.integers(2)])
        given = [list(row) for row in arr] if v.ndim == 2 else list(arr)  # numpy scalars
    elif rep == "object_array":
        given = np.empty(shape, dtype=object)
        for idx in np.ndindex(shape):
            given[idx] = float(v[idx])
    elif rep == "mixed_list":  # Python int, float and bool in one list
        given = (np.clip(np.round(v), -2, 2).astype(int).tolist())
        flat = given if v.ndim == 1 else given[0]
        flat[0] = bool(flat[0] > 0)
        flat[1] = float(v.reshape(-1)[1])
    elif rep == "big_int_list":
        big = rng.random(shape) < 0.5  # Python ints beyond int64: numpy holds them as objects
        given = [[10**30 if x else -(10**20) for x in row] for row in big] if big.ndim == 2 else \
            [10**30 if x else -(10**20) for x in big]
    else:  # box_sample: float32 in [-1, 1], as Box.sample() gives
        given = np.stack([box.sample() for _ in range(int(np.prod(shape)) // 3)]).reshape(shape)
    canonical = _as_float64(given)
    if not np.isfinite(canonical).all():  # also float16 / int overflow of a "valid" value
        return Case(given, f"nonfinite/{rep}", expect=("NaN or inf",))
    return Case(given, f"valid/{rep}", canonical=canonical)


def _wrong_shapes(shape: tuple[int, ...]) -> list[tuple[int, ...]]:
    if len(shape) == 1:
        return [(), (0,), (1,), (2,), (4,), (6,), (1, 3), (3, 1), (3, 3), (2, 3)]
    n = shape[0]
    return [(), (3,), (n,), (n * 3,), (n - 1, 3), (n + 1, 3), (n, 2), (n, 4), (1, n, 3), (n, 3, 1), (3, n), (0, 3)]


def invalid(rng: np.random.Generator, shape: tuple[int, ...], box: spaces.Box) -> Case:
    """A malformed action (never NaN-only: that comes from :func:`valid_or_nonfinite`)."""
    good = rng.uniform(-1, 1, shape)
    kinds = ("nonfinite", "shape", "shape_list", "complex", "complex_zero_imag", "str_numbers", "bytes",
             "datetime", "timedelta", "structured", "object_none", "object_str", "object_list", "object_dict",
             "object_complex", "object_decimal", "list_none", "list_str", "nested_list", "ragged", "overflow_int",
             "none", "str", "bytes_obj", "dict", "set", "generator", "function", "scalar")
    k = kinds[rng.integers(len(kinds))]
    dtype_msg = ("real numbers",)
    if k == "nonfinite":
        return valid_or_nonfinite(rng, shape, box, poison=True)
    if k in ("shape", "shape_list"):
        shapes = _wrong_shapes(shape)
        s = shapes[rng.integers(len(shapes))]
        a = rng.uniform(-1, 1, s)
        return Case(a if k == "shape" else a.tolist(), f"invalid/{k}", expect=("shape",))
    flat_pos = tuple(int(rng.integers(0, d)) for d in shape)

    def obj_with(x):
        o = np.empty(shape, dtype=object)
        for idx in np.ndindex(shape):
            o[idx] = float(good[idx])
        o[flat_pos] = x
        return o

    def list_with(x):
        lst = good.tolist()
        if len(shape) == 2:
            lst[flat_pos[0]][flat_pos[1]] = x
        else:
            lst[flat_pos[0]] = x
        return lst

    if k == "complex":
        given, exp = good + 1j * rng.uniform(-1, 1, shape), dtype_msg
    elif k == "complex_zero_imag":
        given, exp = good.astype(np.complex64 if rng.random() < 0.5 else np.complex128), dtype_msg
    elif k == "str_numbers":
        given, exp = good.astype(str) if rng.random() < 0.5 else good.astype(str).tolist(), dtype_msg
    elif k == "bytes":
        given, exp = good.astype("S8"), dtype_msg
    elif k == "datetime":
        given, exp = np.zeros(shape, dtype="datetime64[s]"), dtype_msg
    elif k == "timedelta":
        given, exp = np.zeros(shape, dtype="timedelta64[ms]"), dtype_msg
    elif k == "structured":
        given, exp = np.zeros(shape, dtype=[("a", np.float64)]), dtype_msg
    elif k.startswith("object_"):
        x = {"object_none": None, "object_str": "0.5", "object_list": [0.1, 0.2], "object_dict": {"gas": 1.0},
             "object_complex": 0.5 + 0j, "object_decimal": decimal.Decimal("0.5")}[k]
        given, exp = obj_with(x), dtype_msg
    elif k == "list_none":
        given, exp = list_with(None), ("real numbers", "shape", "rectangular")
    elif k == "list_str":
        given, exp = list_with("x"), ("real numbers",)
    elif k == "nested_list":
        given, exp = list_with([0.1, 0.2, 0.3]), ("rectangular", "shape")
    elif k == "ragged":
        lst = good.tolist()
        if len(shape) == 2:
            lst[flat_pos[0]] = lst[flat_pos[0]][:2]
        else:
            lst = [lst[0], lst[1:]]
        given, exp = lst, ("rectangular", "shape")
    elif k == "overflow_int":
        given, exp = list_with(10**400 * (1 if rng.random() < 0.5 else -1)), ("float64 range",)
    elif k == "none":
        given, exp = None, dtype_msg
    elif k == "str":
        given, exp = "0.5 0.0 0.0", dtype_msg
    elif k == "bytes_obj":
        given, exp = b"\x00" * 24, dtype_msg
    elif k == "dict":
        given, exp = {"gas": 1.0, "rotation": 0.0, "elevation": 0.0}, dtype_msg
    elif k == "set":
        given, exp = {0.1, 0.2, 0.3}, dtype_msg
    elif k == "generator":
        given, exp = (x for x in good.reshape(-1).tolist()), dtype_msg
    elif k == "function":
        given, exp = print, dtype_msg
    else:  # scalar
        given, exp = float(good.reshape(-1)[0]), ("shape",)
    return Case(given, f"invalid/{k}", expect=exp)


def valid_reset(rng: np.random.Generator, env, vector: bool) -> tuple[dict, str]:
    """kwargs of a valid reset, and a label."""
    kw: dict[str, Any] = {}
    if rng.random() < 0.5:
        kw["seed"] = int(rng.integers(0, 2**31)) if not vector or rng.random() < 0.5 else \
            [int(s) for s in rng.integers(0, 2**31, env.num_envs)]
    r = rng.random()
    if r < 0.2:
        kw["options"] = {}
    elif r < 0.5 and not vector:
        b = env.course.bounds
        lo, hi = np.asarray(b.lo_m, float), np.asarray(b.hi_m, float)
        if rng.random() < 0.5:
            pos = rng.uniform(lo, hi)  # anywhere (maybe inside an obstacle: the first step then crashes)
        else:
            pos = np.clip(np.asarray(env.course.start.region.center_m, float) + rng.normal(0, 0.2, 3), lo, hi)
        opt: dict[str, Any] = {"start_pos_world_m": pos.tolist() if rng.random() < 0.5 else pos.astype(np.float32)}
        if rng.random() < 0.6:
            opt["start_yaw_rad"] = float(rng.choice([rng.uniform(-4, 4), 1e9, -0.0, np.float32(1.5)]))
        kw["options"] = opt
    return kw, "reset/" + ("seed" if "seed" in kw else "noseed") + ("+options" if kw.get("options") else "")


def bad_reset(rng: np.random.Generator, env, vector: bool) -> tuple[dict, str, tuple, tuple[str, ...]]:
    """kwargs of an invalid reset, a label, the exception types allowed and message substrings."""
    seed = int(rng.integers(0, 2**31))
    ve, ge = (ValueError,), (ValueError, gymnasium.error.Error)
    if vector:
        n = env.num_envs
        cases = [
            ({"options": {"reset_mask": np.ones(n, bool)}}, "options", ve, ("options",)),
            ({"options": {"start_pos_world_m": [1.0, 0.0, 1.0]}}, "options", ve, ("options",)),
            ({"options": [("a", 1)]}, "options_type", ve, ("options",)),
            ({"options": "start"}, "options_type", ve, ("options",)),
            ({"seed": -1}, "seed_negative", ve, ("seed",)),
            ({"seed": 1.5}, "seed_float", ve, ("seed",)),
            ({"seed": "0"}, "seed_str", ve, ("seed",)),
            ({"seed": [seed] * (n + 1)}, "seed_len", ve, ("seeds",)),
            ({"seed": [seed + i for i in range(n - 1)] + [-5]}, "seed_list_bad_last", ve, ("seeds",)),
            ({"seed": [seed, seed + 1, 2.5] + [seed] * (n - 3)}, "seed_list_float", ve, ("seeds",)),
            ({"seed": seed, "options": {"x": 1}}, "seed+options", ve, ("options",)),
        ]
    else:
        b = env.course.bounds
        inside = np.asarray(env.course.start.region.center_m, float).tolist()
        outside = (np.asarray(b.hi_m, float) + rng.uniform(0.01, 1e6, 3)).tolist()
        cases = [
            ({"options": {"start": 3}}, "options_unknown", ve, ("unknown keys",)),
            ({"options": {"start_pos_world_m": inside, "reset_mask": True}}, "options_unknown", ve, ("unknown keys",)),
            ({"options": [("start_pos_world_m", inside)]}, "options_type", ve, ("options",)),
            ({"options": "start_pos_world_m"}, "options_type", ve, ("options",)),
            ({"options": {"start_pos_world_m": inside[:2]}}, "start_pos_shape", ve, ("start_pos_world_m",)),
            ({"options": {"start_pos_world_m": [inside[0], np.nan, inside[2]]}}, "start_pos_nan", ve,
             ("start_pos_world_m",)),
            ({"options": {"start_pos_world_m": [np.inf, 0.0, 1.0]}}, "start_pos_inf", ve, ("start_pos_world_m",)),
            ({"options": {"start_pos_world_m": outside}}, "start_pos_out_of_bounds", ve, ("bounds",)),
            ({"options": {"start_pos_world_m": ["1", "0", "1"]}}, "start_pos_str", ve, ("start_pos_world_m",)),
            ({"options": {"start_pos_world_m": np.array(inside) + 0j}}, "start_pos_complex", ve,
             ("start_pos_world_m",)),
            ({"options": {"start_pos_world_m": None}}, "start_pos_none", ve, ("start_pos_world_m",)),
            ({"options": {"start_pos_world_m": {"x": 1}}}, "start_pos_dict", ve, ("start_pos_world_m",)),
            ({"options": {"start_pos_world_m": inside, "start_yaw_rad": np.nan}}, "yaw_nan", ve, ("start_yaw_rad",)),
            ({"options": {"start_pos_world_m": inside, "start_yaw_rad": "north"}}, "yaw_str", ve, ("start_yaw_rad",)),
            ({"options": {"start_pos_world_m": inside, "start_yaw_rad": None}}, "yaw_none", ve, ("start_yaw_rad",)),
            ({"options": {"start_pos_world_m": inside, "start_yaw_rad": [0.1, 0.2]}}, "yaw_shape", ve,
             ("start_yaw_rad",)),
            ({"options": {"start_yaw_rad": 0.5}}, "yaw_without_pos", ve, ("start_yaw_rad",)),
            ({"seed": seed, "options": {"start_pos_world_m": [np.nan] * 3}}, "seed+bad_options", ve,
             ("start_pos_world_m",)),
            ({"seed": -1}, "seed_negative", ge, ("Seed", "seed")),
            ({"seed": 1.5}, "seed_float", ge, ("Seed", "seed")),
            ({"seed": "0"}, "seed_str", ge, ("Seed", "seed")),
        ]
    kw, label, exc, expect = cases[rng.integers(len(cases))]
    return kw, "bad_reset/" + label, exc, expect


# --------------------------------------------------------------------------- the fuzz loop
@dataclass
class Report:
    steps: int = 0
    rejected_actions: int = 0
    rejected_resets: int = 0
    resets: int = 0
    episodes: int = 0
    problems: int = 0
    problem_samples: list[str] = field(default_factory=list)
    labels: dict[str, int] = field(default_factory=dict)

    def problem(self, where: str, what: str) -> None:
        self.problems += 1
        if len(self.problem_samples) < MAX_PROBLEMS_KEPT:
            self.problem_samples.append(f"{where}: {what}")

    def count(self, label: str) -> None:
        self.labels[label] = self.labels.get(label, 0) + 1


def _finite_info(info: dict, where: str, rep: Report) -> None:
    """Every numeric info entry finite (obstacle_distance_m: +inf allowed when nothing is in view)."""
    for k, v in info.items():
        if k in ("final_obs", "final_info") or k.startswith("_"):
            continue
        arr = np.asarray(v)
        if arr.dtype.kind not in "biuf":
            continue
        if k == "obstacle_distance_m":
            if np.isnan(arr).any() or (arr < 0).any():
                rep.problem(where, f"info[{k}] = {v!r}")
        elif not np.isfinite(arr).all():
            rep.problem(where, f"info[{k}] not finite: {v!r}")


class Stream:
    """One fuzzed env and its twin."""

    def __init__(self, course: str, vector: bool, cfg: EnvConfig, seed: int, rep: Report):
        self.vector, self.rep = vector, rep
        self.where0 = f"{course}/{'vector' if vector else 'single'}"
        make: Callable[[], Any] = (lambda: ScanNavVectorEnv(course, num_envs=NUM_ENVS, config=cfg)) if vector \
            else (lambda: ScanNavEnv(course, config=cfg))
        self.env, self.twin = make(), make()
        self.shape = (NUM_ENVS, 3) if vector else (3,)
        self.obs_space = self.env.observation_space
        self.single_obs_space = self.env.single_observation_space if vector else self.env.observation_space
        self.box = spaces.Box(-1.0, 1.0, (3,), np.float32, seed=seed + 1)
        self.prev_obs: Any = None
        self.prev_obs_copy: Any = None
        self.k = 0
        out_a, out_b = self.env.reset(seed=seed), self.twin.reset(seed=seed)
        self._after_reset(out_a, out_b, "initial reset")

    @property
    def where(self) -> str:
        return f"{self.where0}#{self.k}"

    def state(self, env) -> dict:
        st = env.task.state_dict()
        if not self.vector:
            st["np_random"] = env.np_random.bit_generator.state if env._np_random is not None else None
            st["path_len"] = len(env._path)
        return st

    def _check_obs(self, obs, what: str) -> None:
        if not self.obs_space.contains(obs):
            bad = {k: (v.dtype, v.shape, float(np.nanmin(v)) if v.size else None, float(np.nanmax(v)) if v.size
                       else None, bool(np.isnan(v).any()) if v.dtype.kind == "f" else False) for k, v in obs.items()}
            self.rep.problem(self.where, f"{what} outside the observation space: {bad}")

    def _after_reset(self, out_a, out_b, label: str) -> None:
        d = diff(out_a, out_b)
        if d:
            self.rep.problem(self.where, f"{label}: differs from the twin at {d}")
        self._check_obs(out_a[0], f"{label} obs")
        _finite_info(out_a[1], self.where, self.rep)
        self._remember(out_a[0])

    def _remember(self, obs) -> None:
        self.prev_obs, self.prev_obs_copy = obs, copy_tree(obs)

    def _check_prev_obs(self) -> None:
        if self.prev_obs is not None and diff(self.prev_obs, self.prev_obs_copy):
            self.rep.problem(self.where, "an observation returned earlier was changed by a later call")

    def valid_step(self, case: Case) -> int:
        rep = self.rep
        try:
            out_a = self.env.step(case.given)
        except Exception as e:  # noqa: BLE001 - any exception here is a finding
            rep.problem(self.where, f"valid action ({case.label}) raised {type(e).__name__}: {e}")
            self._resync()
            return 0
        out_b = self.twin.step(case.canonical)
        self._check_prev_obs()
        d = diff(out_a, out_b)
        if d:
            rep.problem(self.where, f"step ({case.label}) differs from the twin at {d}")
        obs, reward, term, trunc, info = out_a
        self._check_obs(obs, "obs")
        if self.vector:
            if not (isinstance(reward, np.ndarray) and reward.shape == (NUM_ENVS,) and np.isfinite(reward).all()):
                rep.problem(self.where, f"rewards not finite: {reward!r}")
            if term.dtype != np.bool_ or trunc.dtype != np.bool_:
                rep.problem(self.where, "terminated/truncated not bool arrays")
            if "final_obs" in info:
                for i in np.flatnonzero(info["_final_obs"]):
                    fo = {k: v[i] for k, v in info["final_obs"].items()}
                    if not self.single_obs_space.contains(fo):
                        rep.problem(self.where, f"final_obs[{i}] outside the observation space")
                _finite_info(info["final_info"], self.where, rep)
                rep.episodes += int(info["_final_obs"].sum())
            pose = np.concatenate([info["pos_world_m"].ravel(), info["yaw_rad"].ravel()])
        else:
            if not (isinstance(reward, float) and np.isfinite(reward)):
                rep.problem(self.where, f"reward not a finite float: {reward!r}")
            if not (isinstance(term, bool) and isinstance(trunc, bool)):
                rep.problem(self.where, "terminated/truncated not bools")
            pose = np.append(info["pos_world_m"], info["yaw_rad"])
        if not np.isfinite(pose).all() or not np.isfinite(self.env.task.world.vel_world_mps).all():
            rep.problem(self.where, f"pose not finite: {pose!r}")
        _finite_info(info, self.where, rep)
        self._remember(obs)
        rep.steps += NUM_ENVS if self.vector else 1
        if not self.vector and (term or trunc):
            rep.episodes += 1
            return 1
        return 0

    def expect_rejected(self, call: Callable[[], Any], label: str, exc: tuple, expect: tuple[str, ...],
                        name: str) -> None:
        rep = self.rep
        try:
            call()
        except exc as e:
            msg = str(e)
            if not any(s in msg for s in expect) or (name and name not in msg):
                rep.problem(self.where, f"{label}: message {msg!r} names none of {expect}")
        except Exception as e:  # noqa: BLE001
            rep.problem(self.where, f"{label}: raised {type(e).__name__} instead of {exc[0].__name__}: {e}")
        else:
            rep.problem(self.where, f"{label}: accepted")
            # The env moved on; put the twin in the same place so later comparisons stay meaningful.
            self._resync()
            return
        d = diff(self.state(self.env), self.state(self.twin))
        if d:
            rep.problem(self.where, f"{label}: state changed before raising ({d})")
            self._resync()
        self._check_prev_obs()

    def _resync(self) -> None:
        """After a finding, copy the twin's full state into the env, so later findings are not its echo."""
        self.env.task.load_state_dict(self.twin.task.state_dict())
        # load_state_dict re-renders, and with camera noise on that draws from rngs[0]: restore them after it.
        for r, t in zip(self.env.task.rngs, self.twin.task.rngs):
            r.bit_generator.state = t.bit_generator.state
        self.env.task.frame = copy.deepcopy(self.twin.task.frame)
        if not self.vector:
            self.env.np_random.bit_generator.state = self.twin.np_random.bit_generator.state
            self.env._path = [p.copy() for p in self.twin._path]
        self.prev_obs = None

    def reset_both(self, kw: dict, label: str) -> None:
        try:
            out_a = self.env.reset(**kw)
        except Exception as e:  # noqa: BLE001
            self.rep.problem(self.where, f"{label} {kw!r} raised {type(e).__name__}: {e}")
            self._resync()
            return
        out_b = self.twin.reset(**kw)
        self.rep.resets += 1
        self._after_reset(out_a, out_b, label)


def fuzz(n_actions: int, seed: int = 0, courses=COURSES, kinds=("single", "vector"),
         log: Callable[[str], None] | None = print) -> dict:
    """The fuzzer's core: ``n_actions`` actions spread evenly over the (course, kind) streams; returns the JSON dict."""
    rep = Report()
    streams = [(c, k) for c in courses for k in kinds]
    master = np.random.default_rng(seed)
    per_stream = []
    t_all = time.perf_counter()
    for si, (course, kind) in enumerate(streams):
        vector = kind == "vector"
        cfg = CONFIGS[si % len(CONFIGS)]
        rng = np.random.default_rng(master.integers(2**63))
        st = Stream(course, vector, cfg, int(rng.integers(2**31)), rep)
        steps0, rej0, prob0 = rep.steps, rep.rejected_actions + rep.rejected_resets, rep.problems
        done = 0
        per = n_actions // len(streams) + (si < n_actions % len(streams))
        t0 = time.perf_counter()
        while done < per:
            st.k += 1
            r = rng.random()
            if r < P_RESET:
                kw, label = valid_reset(rng, st.env, vector)
                rep.count(label)
                st.reset_both(kw, label)
            elif r < P_RESET + P_BAD_RESET:
                kw, label, exc, expect = bad_reset(rng, st.env, vector)
                rep.count(label)
                st.expect_rejected(lambda: st.env.reset(**kw), label, exc, expect, "")
                rep.rejected_resets += 1
            elif r < P_RESET + P_BAD_RESET + P_INVALID_ACTION:
                case = invalid(rng, st.shape, st.box)
            else:
                case = valid_or_nonfinite(rng, st.shape, st.box, poison=False)
            if r >= P_RESET + P_BAD_RESET:
                rep.count(case.label)
                if case.canonical is None:  # invalid (also a valid value that overflowed a float16/float32 cast)
                    st.expect_rejected(lambda: st.env.step(case.given), case.label, (ValueError,), case.expect,
                                       "actions" if vector else "action")
                    rep.rejected_actions += 1
                    done += 1
                    continue
                ended = st.valid_step(case)
                done += NUM_ENVS if vector else 1
                if ended:  # a Gymnasium user resets after the end of an episode
                    kw, label = valid_reset(rng, st.env, vector)
                    rep.count(label)
                    st.reset_both(kw, label)
        dt = time.perf_counter() - t0
        steps = rep.steps - steps0
        per_stream.append({"course": course, "kind": kind, "obs_mode": cfg.obs_mode, "start": cfg.start.mode,
                           "noise": cfg.noise.enabled, "steps": steps,
                           "rejected": rep.rejected_actions + rep.rejected_resets - rej0,
                           "problems": rep.problems - prob0, "seconds": round(dt, 2),
                           "steps_per_s": round(steps / dt, 1)})
        if log:
            p = per_stream[-1]
            log(f"{course:8s} {kind:6s} ({cfg.obs_mode}, {cfg.start.mode}{', noise' if cfg.noise.enabled else ''}): "
                f"{p['steps']:8d} valid steps, {p['rejected']:6d} rejected, {p['problems']} problems, "
                f"{p['steps_per_s']:7.0f} steps/s (twin included: x2 env steps)")
    dt = time.perf_counter() - t_all
    return {
        "steps": rep.steps, "rejected": rep.rejected_actions + rep.rejected_resets,
        "problems": rep.problems,
        "actions": rep.steps + rep.rejected_actions, "rejected_actions": rep.rejected_actions,
        "rejected_resets": rep.rejected_resets, "resets": rep.resets, "episodes": rep.episodes,
        "steps_per_s": round(rep.steps / dt, 1), "seconds": round(dt, 1),
        "problem_samples": rep.problem_samples, "labels": dict(sorted(rep.labels.items())),
        "streams": per_stream, "seed": seed, "num_envs_vector": NUM_ENVS,
        "cpu_count": os.cpu_count(), "machine": cpu_model(),
    }


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="10^5 actions instead of 10^6")
    p.add_argument("--actions", type=int, default=None, help="number of actions (overrides --quick)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--courses", default=",".join(COURSES))
    args = p.parse_args(argv)
    n = args.actions or (10**5 if args.quick else 10**6)
    res = fuzz(n, seed=args.seed, courses=tuple(args.courses.split(",")))
    for s in res["problem_samples"]:
        print("PROBLEM", s)
    print(f"{res['actions']} actions ({res['steps']} valid env steps, {res['rejected_actions']} invalid rejected), "
          f"{res['resets']} resets, {res['rejected_resets']} bad resets rejected, {res['episodes']} episodes ended; "
          f"{res['problems']} problems; {res['steps_per_s']:.0f} valid steps/s with the twin, {res['seconds']} s")
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
