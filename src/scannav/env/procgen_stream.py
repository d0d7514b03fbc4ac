"""The seeded supply of generated courses for the procgen envs (:mod:`scannav.env.procgen_env`).

:class:`ProcgenEnvConfig` says where the courses come from (a refreshed pool or a fresh course per episode,
fixed courses mixed in, the difficulty curriculum, camera-noise randomisation, and the share of
"goals anywhere" courses of the goal-conditioned navigator); :class:`CourseStream` draws them reproducibly,
its state plain data for checkpoints. See the module doc of :mod:`scannav.env.procgen_env`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from ..world.course import Course
from ..world.course_yaml import load_course
from ..world.mirror import load_mirrored
from ..world.recolor import recolor_course
from ..world.procgen import ProcgenConfig, check_modules, check_probability, generate_course
from .noise import NoiseConfig

TEST_SEED_BASE = 1_000_000
"""Generator seeds of held-out test courses start here; training streams stay below."""
VALIDATION_SEED_BASE = 2_000_000
"""Generator seeds of the validation courses (``scannav watch`` on a procgen run) start here."""
STREAM_STRIDE = 100_000
"""Courses per training stream: stream ``s`` uses generator seeds ``s * STREAM_STRIDE + k``."""
ANYWHERE = "anywhere"
"""The fourth entry of the spec of a goals-anywhere course: ``("gen", seed, difficulty, "anywhere")``."""
ANYWHERE_DRAW_TAG = 0xA11
"""Whether generator seed ``g`` gives a goals-anywhere course is ``default_rng([g, ANYWHERE_DRAW_TAG])``'s draw."""
MIRRORED = "mirrored"
"""The third entry of the spec of a mirrored fixed course: ``("fixed", name, "mirrored")``."""
RECOLOR = "recolor:"
"""The last entry of the spec of a repainted course is ``f"recolor:{k}"``, palette seed ``k``
(:func:`scannav.world.recolor.recolor_course`)."""
RECOLOR_DRAW_TAG = 0xC01
"""Whether generator seed ``g`` gives a repainted course is ``default_rng([g, RECOLOR_DRAW_TAG])``'s draw;
its palette seed is ``g``."""
FIXED_PALETTES = 1000
"""A repainted fixed course's palette seed is drawn from [0, FIXED_PALETTES)."""


@dataclass(frozen=True)
class ProcgenEnvConfig:
    """Where the courses of a procgen env come from (see module doc)."""

    seed: int = 0
    """Course stream seed (0..9 keeps clear of the test seeds)."""
    difficulty: float = 0.5
    """Difficulty in [0, 1] of generated courses (the curriculum's starting point)."""
    difficulty_spread: float = 0.25
    """Each new course's difficulty is drawn from [difficulty - spread, difficulty] (clipped to [0, 1]), so
    easier courses stay in the mix."""
    pool_size: int = 64
    """Courses in the pool; 0 = a fresh course every episode."""
    refresh_every_episodes: int = 16
    """Finished episodes (over all sub-envs) between replacing the pool's oldest course."""
    mix_courses: tuple[str, ...] = ()
    """Fixed courses (shipped names or YAML paths) also flown, e.g. ("static", "dynamic")."""
    mix_prob: float = 0.0
    """Share of episodes that fly one of ``mix_courses``."""
    mix_mirror_prob: float = 0.0
    """Share of the ``mix_courses`` episodes flown on the course's mirror image (y -> -y,
    :func:`scannav.world.mirror.mirror_course`), so that a policy cannot learn a fixed course's turns by
    heart: the shipped general flew static at 60% and its mirror image at 0% (reports/notes.md). Generated
    courses need none: the generator draws every side with equal odds. 0 leaves every stream as it was."""
    curriculum: bool = False
    """Move the difficulty of new courses by the success rate of episodes on generated courses (episodes on
    ``mix_courses`` do not count: their success says nothing about the generated courses' difficulty)."""
    curriculum_window: int = 200
    """Episodes the success rate is measured over (the difficulty changes at most once per window)."""
    curriculum_up: float = 0.7
    """Success rate above which the difficulty rises a step."""
    curriculum_down: float = 0.6
    """Success rate below which the difficulty falls a step."""
    curriculum_step: float = 0.05
    """Difficulty step."""
    noise_randomisation: bool = False
    """Draw camera-noise parameters per episode (paper §6.2); the episode's noise is off with 1 - noise_prob."""
    noise_prob: float = 0.8
    """Share of episodes with camera noise when ``noise_randomisation`` is on."""
    goal_anywhere_prob: float = 0.0
    """Share of generated courses cut to a random route section, start and goal anywhere and no H sign
    (``ProcgenConfig.goal_anywhere``), for the goal-conditioned navigator; whether a course is one is drawn
    per generator seed, apart from the stream's draws (0 leaves every stream as it was)."""
    recolor_prob: float = 0.0
    """Share of courses, generated and fixed, flown repainted from a random palette of 1-4 colours
    (:func:`scannav.world.recolor.recolor_course`; the goal sign keeps its H), so that a policy learns
    obstacles from depth and shading, not from the generator's colours. For a generated course it is drawn
    per generator seed, for a fixed one per episode, apart from the stream's other draws (0 leaves every
    stream as it was)."""
    generator: ProcgenConfig = field(default_factory=ProcgenConfig)
    """Generator settings (its ``difficulty`` is replaced per course)."""

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ValueError(f"ProcgenEnvConfig.{name} {why}, got {getattr(self, name)!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < TEST_SEED_BASE // STREAM_STRIDE:
            bad("seed", f"must be an integer in [0, {TEST_SEED_BASE // STREAM_STRIDE})")
        for name in ("difficulty", "difficulty_spread", "mix_prob", "mix_mirror_prob", "curriculum_up",
                     "curriculum_down", "curriculum_step", "noise_prob", "goal_anywhere_prob", "recolor_prob"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 <= v <= 1):
                bad(name, "must be a number in [0, 1]")
        for name, lo in (("pool_size", 0), ("refresh_every_episodes", 1), ("curriculum_window", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                bad(name, f"must be an integer >= {lo}")
        if self.curriculum_down > self.curriculum_up:
            bad("curriculum_down", f"must be <= curriculum_up {self.curriculum_up}")
        if self.mix_prob > 0 and not self.mix_courses:
            bad("mix_prob", "needs mix_courses")
        if self.mix_mirror_prob > 0 and not (self.mix_courses and self.mix_prob > 0):
            bad("mix_mirror_prob", "needs mix_courses and mix_prob > 0")
        if not isinstance(self.mix_courses, tuple):
            bad("mix_courses", "must be a tuple of course names or paths")
        # Checked here, not first at the first course: a run folder is never made for a stream that cannot draw.
        check_probability(self.generator.hall_prob, "ProcgenEnvConfig.generator.hall_prob")
        check_probability(self.generator.door_prob, "ProcgenEnvConfig.generator.door_prob")
        check_probability(self.generator.topology_prob, "ProcgenEnvConfig.generator.topology_prob")
        check_modules(self.generator, "ProcgenEnvConfig.generator.modules")


def random_noise(rng: np.random.Generator, prob: float) -> NoiseConfig:
    """Camera noise for one episode (paper §6.2): off with 1 - ``prob``, else parameters spanning the default
    profile to a Kinect-like one (disparity quantisation, up to 8% dropout, RGB noise up to 8 levels)."""
    if rng.random() >= prob:
        return NoiseConfig(enabled=False)
    scale = float(rng.uniform(0.5, 3.0))
    return NoiseConfig(
        enabled=True, depth_sigma_base_m=0.0012 * scale, depth_sigma_quad_per_m=0.0019 * scale,
        depth_dropout_prob=float(rng.uniform(0.0, 0.08)),
        disparity_fb_px_m=float(rng.uniform(35.0, 60.0)) if rng.random() < 0.5 else 0.0,
        rgb_noise_std=float(rng.uniform(0.0, 8.0)), rgb_brightness_jitter=float(rng.uniform(0.0, 0.25)))


class CourseStream:
    """The seeded supply of courses for one env (see module doc); state is plain data for checkpoints."""

    def __init__(self, cfg: ProcgenEnvConfig, seed: int | None = None, first_k: int = 0):
        """``seed`` is mixed into the draw generator; ``first_k`` is the stream position of the first course
        (parallel streams, e.g. Ray workers, start at different positions so that they fly different courses)."""
        self.cfg = cfg
        self.rng = np.random.default_rng([cfg.seed, 0xC0FFEE] + ([] if seed is None else [int(seed)]))
        self.next_k = int(first_k)
        self.difficulty = float(cfg.difficulty)
        self.recent: deque[bool] = deque(maxlen=cfg.curriculum_window)
        self.since_change = 0
        self.finished = 0
        self._cache: dict[tuple, Course] = {}
        self.pool: list[tuple] = [self._new_spec() for _ in range(cfg.pool_size)]
        for spec in self.pool:  # generate the pool up front, off the stepping path
            self.course(spec)

    # A spec names a course reproducibly: ("gen", generator seed, difficulty), ("gen", seed, difficulty,
    # "anywhere") for a goals-anywhere course, ("fixed", name), or ("fixed", name, "mirrored"); any of them
    # may end in "recolor:<palette seed>" for a repainted course.
    def _new_spec(self) -> tuple:
        cfg = self.cfg
        d = float(np.clip(self.difficulty - self.rng.uniform(0.0, cfg.difficulty_spread), 0.0, 1.0))
        seed = cfg.seed * STREAM_STRIDE + self.next_k % STREAM_STRIDE
        self.next_k += 1
        spec: tuple = ("gen", int(seed), round(d, 4))
        p = cfg.goal_anywhere_prob
        if p > 0 and np.random.default_rng([int(seed), ANYWHERE_DRAW_TAG]).random() < p:
            spec += (ANYWHERE,)
        if cfg.recolor_prob > 0 and np.random.default_rng([int(seed), RECOLOR_DRAW_TAG]).random() < cfg.recolor_prob:
            spec += (f"{RECOLOR}{int(seed)}",)
        return spec

    def is_cached(self, spec: tuple) -> bool:
        """Whether the course of ``spec`` is held (in the pool, a fixed course, or not yet pruned)."""
        return spec in self._cache

    def course(self, spec: tuple) -> Course:
        """The course a spec names (generated or loaded once, then cached while in use)."""
        if spec not in self._cache:
            palette = recolor_seed(spec)
            base = spec[:-1] if palette is not None else spec
            if base[0] == "gen":
                gen = replace(self.cfg.generator, goal_anywhere=True) if base[3:] == (ANYWHERE,) else self.cfg.generator
                course = generate_course(base[1], base[2], gen)
            elif base[2:] == (MIRRORED,):
                course = load_mirrored(base[1])
            else:
                course = load_course(base[1])
            self._cache[spec] = course if palette is None else recolor_course(course, palette)
        return self._cache[spec]

    def draw(self) -> tuple:
        """The spec of the next episode's course."""
        cfg = self.cfg
        if cfg.mix_courses and self.rng.random() < cfg.mix_prob:
            name = cfg.mix_courses[int(self.rng.integers(len(cfg.mix_courses)))]
            # Drawn only when asked for, so that a stream without mirroring makes the same draws as before.
            spec: tuple = ("fixed", name)
            if cfg.mix_mirror_prob > 0 and self.rng.random() < cfg.mix_mirror_prob:
                spec += (MIRRORED,)
            if cfg.recolor_prob > 0 and self.rng.random() < cfg.recolor_prob:
                spec += (f"{RECOLOR}{int(self.rng.integers(FIXED_PALETTES))}",)
            return spec
        if cfg.pool_size == 0:
            return self._new_spec()
        return self.pool[int(self.rng.integers(len(self.pool)))]

    def episode_done(self, success: bool, in_use: set, spec: tuple | None = None) -> None:
        """Count a finished episode on the course ``spec`` (None: a generated one): the pool refresh and the
        curriculum; drop cached courses not in use."""
        cfg = self.cfg
        self.finished += 1
        # Only generated courses move the curriculum: a hard fixed course in the mix (the static course's
        # pipe) would otherwise drag the success rate under curriculum_down and the difficulty to 0 (seen in
        # the first general run: its stream ended at difficulty 0.0 after 1M steps, reports/notes.md).
        if cfg.curriculum and (spec is None or spec[0] == "gen"):
            self.recent.append(bool(success))
            self.since_change += 1
            if self.since_change >= cfg.curriculum_window and len(self.recent) == cfg.curriculum_window:
                rate = float(np.mean(self.recent))
                step = cfg.curriculum_step if rate > cfg.curriculum_up else -cfg.curriculum_step if rate < cfg.curriculum_down else 0.0
                if step:
                    self.difficulty = float(np.clip(self.difficulty + step, 0.0, 1.0))
                    self.since_change = 0
        if cfg.pool_size and self.finished % cfg.refresh_every_episodes == 0:
            self.pool.pop(0)
            self.pool.append(self._new_spec())
        keep = set(self.pool) | in_use
        # Fixed courses stay loaded; repainted ones are as many as their palettes, so they go like generated ones.
        for spec in [s for s in self._cache if s not in keep and (s[0] == "gen" or recolor_seed(s) is not None)]:
            del self._cache[spec]

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "next_k": self.next_k, "difficulty": self.difficulty,
                "recent": [bool(x) for x in self.recent], "since_change": self.since_change,
                "finished": self.finished, "pool": [list(s) for s in self.pool]}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.next_k, self.difficulty = int(state["next_k"]), float(state["difficulty"])
        self.recent = deque((bool(x) for x in state["recent"]), maxlen=self.cfg.curriculum_window)
        self.since_change, self.finished = int(state["since_change"]), int(state["finished"])
        self.pool = [_spec(s) for s in state["pool"]]


def recolor_seed(spec: tuple) -> int | None:
    """The palette seed of a repainted course's spec, or None for a course flown in its own colours."""
    last = spec[-1]
    if isinstance(last, str) and last.startswith(RECOLOR):
        return int(last[len(RECOLOR):])
    return None


def _spec(s) -> tuple:
    """A spec from its checkpoint form (a list)."""
    palette = recolor_seed(tuple(s))
    tail: tuple = () if palette is None else (f"{RECOLOR}{palette}",)
    s = list(s) if palette is None else list(s)[:-1]
    if s[0] != "gen":
        return ("fixed", str(s[1])) + ((MIRRORED,) if len(s) > 2 and s[2] == MIRRORED else ()) + tail
    return ("gen", int(s[1]), float(s[2])) + ((ANYWHERE,) if len(s) > 3 and s[3] == ANYWHERE else ()) + tail
