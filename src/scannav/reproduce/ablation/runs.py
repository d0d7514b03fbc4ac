"""Ablation of the start-state schemes (paper §3.1): neither, RSP only, RSP+CSS (issue 7).

The paper claims that RSP (§3.1.1) helps "the agent to learn faster, in a
balanced way" and that CSS (§3.1.2), alternated with RSP, makes it focus on
the parts of the course it does worst from. This driver trains the three
variants from scratch with equal env-step budgets and several seeds each:

* ``"D"``   - "neither": every training episode starts at the course start;
* ``"RSP"`` - "RSP only": every episode starts at a random pose along the route;
* ``"CSS"`` - "RSP+CSS": in this code base CSS *is* RSP alternating with a start
  in the subset of minimum value (:mod:`scannav.env.starts`), i.e. RSP+CSS.

**Why success is measured from the course start.** Training-episode success
is not a fair comparison: an RSP or CSS start may lie a metre before the goal
and succeed by flying straight, so RSP runs look better on their own training
curves without being able to fly the course. Every ``eval_every_updates``
updates (and once at step 0, the untrained policy) the current policy is
therefore flown deterministically from the start distribution D for
``eval_episodes`` episodes on validation seeds ``eval_seed + k`` (the same
episodes at every evaluation and for every run, so curves differ only by the
policy) - the paper's metric (Table 1, "starting from the beginning of the
environment"). The training return is plotted too, labelled as not comparable.

Layout of ``out_dir``::

    <scheme>-s<seed>/config.json    the resolved config (train + env + ablation)
    <scheme>-s<seed>/episodes.csv   training episodes (scannav.runs.EpisodeLog)
    <scheme>-s<seed>/evals.csv      success from start (columns of scannav.eval.watch)
    <scheme>-s<seed>/done.json      written last: global_step, train_wall_s, steps_per_s
    ablation.png, ablation.md, summary.json   (scannav ablate: report.write_report, from figure.plot_ablation
                                              and table.ablation_summary)

A run folder with ``done.json`` is skipped, so the command continues after an
interruption; a folder without it is deleted and that run redone from scratch
(a PPO run cannot be resumed without a checkpoint, and none is kept: the
folders stay small).
"""

from __future__ import annotations

import json
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

SCHEMES = ("D", "RSP", "CSS")
"""Start modes compared (values of :class:`scannav.env.starts.StartConfig` ``mode``)."""
LABELS = {"D": "neither", "RSP": "RSP only", "CSS": "RSP+CSS"}
"""Label of each scheme in plots and tables."""
DONE_JSON = "done.json"
RUN_RE = re.compile(r"^(D|RSP|CSS)-s(\d+)$")
"""Name of a run folder: scheme and seed (see :func:`run_name`)."""


@dataclass(frozen=True)
class AblationConfig:
    """What the ablation trains and how it measures; every run gets the same budget."""

    course: str = "slalom"
    """Course name or YAML path. slalom (four alternating half walls, ~3-7 min per run on one core):
    on tiny (two obstacles) starting only at the course start already reached 80-100% success within
    8k steps in a first try, too easy to show any effect of the start scheme."""
    obs_mode: str = "rgbd"
    """Observation mode of every run: "depth", "rgb" or "rgbd" (paper: RGB-D)."""
    schemes: tuple[str, ...] = SCHEMES
    """Start schemes to compare: "D" (neither), "RSP" (RSP only), "CSS" (RSP+CSS)."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Seeds of each scheme (weight init, action noise, env resets); the issue asks for >= 3."""
    total_env_steps: int = 32_768
    """Env steps per run (summed over envs), equal for every run; a multiple of num_envs x horizon_steps.
    32,768 = 8 envs x 128 steps x 32 updates, the budget in which RSP+CSS learns tiny from depth
    (tests/test_learning.py); pilot on the loaded 2-core machine: ~5.5 s wall, ~2.5 s CPU per update."""
    num_envs: int = 8
    """Parallel envs of each run's native vector env."""
    horizon_steps: int = 128
    """T, steps per env per PPO update (so one update is num_envs x horizon_steps env steps)."""
    eval_every_updates: int = 4
    """Evaluate success from the course start every this many updates (and at step 0 and at the end);
    4 gives 9 points per default run at ~3 s each, under 10% of the training time."""
    eval_episodes: int = 10
    """Episodes from the course start per evaluation."""
    eval_seed: int = 10_000
    """Evaluation episode k is reset with seed ``eval_seed + k`` (validation seeds, disjoint from the
    report's 0..99)."""
    torch_threads: int = 1
    """torch threads per run (1: other jobs share the 2 cores)."""
    bf16: str = "off"
    """TrainConfig.bf16 of every run ("off", "on", "auto"): bf16 autocast of the conv trunks."""
    max_steps: int | None = None
    """Episode step limit for training and evaluation (None: from the route length)."""

    def __post_init__(self) -> None:
        from ...env.config import OBS_MODES

        if not isinstance(self.course, str) or not self.course:
            raise ValueError(f"AblationConfig.course must be a non-empty string, got {self.course!r}")
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"AblationConfig.obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        bad = [s for s in self.schemes if s not in SCHEMES]
        if not self.schemes or bad:
            raise ValueError(f"AblationConfig.schemes must be a non-empty subset of {SCHEMES}, got {self.schemes!r}")
        if len(set(self.schemes)) != len(self.schemes):
            raise ValueError(f"AblationConfig.schemes has duplicates: {self.schemes!r}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or \
                not all(isinstance(s, int) and s >= 0 for s in self.seeds):
            raise ValueError(f"AblationConfig.seeds must be distinct non-negative ints, got {self.seeds!r}")
        for name in ("num_envs", "horizon_steps", "eval_every_updates", "eval_episodes", "torch_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"AblationConfig.{name} must be >= 1, got {getattr(self, name)}")
        per_update = self.num_envs * self.horizon_steps
        if self.total_env_steps < per_update or self.total_env_steps % per_update:
            # An exact multiple, or the trainer overshoots and runs would not have equal budgets.
            k = max(1, round(self.total_env_steps / per_update))
            raise ValueError(f"AblationConfig.total_env_steps must be a positive multiple of num_envs x "
                             f"horizon_steps = {per_update}, got {self.total_env_steps} (e.g. {k * per_update})")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"AblationConfig.max_steps must be >= 1 or None, got {self.max_steps}")

    @property
    def num_updates(self) -> int:
        """PPO updates per run."""
        return self.total_env_steps // (self.num_envs * self.horizon_steps)


def run_name(scheme: str, seed: int) -> str:
    """Folder name of one run, e.g. ``"CSS-s0"``."""
    return f"{scheme}-s{seed}"


def run_ablation(cfg: AblationConfig, out_dir: str | Path, log: Callable[[str], None] = print) -> list[Path]:
    """Train every (scheme, seed) into ``out_dir/<scheme>-s<seed>/``; returns the run folders.

    Finished runs (``done.json`` present) are skipped; unfinished folders are deleted and redone.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    folders = []
    for scheme in cfg.schemes:
        for seed in cfg.seeds:
            run_dir = out / run_name(scheme, seed)
            folders.append(run_dir)
            if (run_dir / DONE_JSON).is_file():
                _check_same_setup(cfg, run_dir)
                log(f"{run_dir.name}: finished earlier, skipped")
                continue
            if run_dir.exists():
                log(f"{run_dir.name}: unfinished folder from an interrupted run, deleting it and training again")
                shutil.rmtree(run_dir)
            train_one(cfg, scheme, seed, run_dir, log)
    return folders


_RESULT_FIELDS = ("course", "obs_mode", "total_env_steps", "num_envs", "horizon_steps", "eval_every_updates",
                  "eval_episodes", "eval_seed", "max_steps", "bf16")
"""AblationConfig fields a finished run must share with the current config (not schemes, seeds, threads);
a field missing from an older run's config counts as its default (bf16 came later: those runs were float32)."""


def _check_same_setup(cfg: AblationConfig, run_dir: Path) -> None:
    """ValueError if a finished run was made with another budget or evaluation: skipping it would mix setups."""
    from ...configio import config_to_dict
    from ...runs import read_run_config

    old = read_run_config(run_dir).get("ablation", {})
    new = config_to_dict(cfg)
    defaults = config_to_dict(AblationConfig())
    diff = [f"{k}: {old.get(k, defaults[k])!r} there, {new[k]!r} now" for k in _RESULT_FIELDS
            if old.get(k, defaults[k]) != new[k]]
    if diff:
        raise ValueError(f"{run_dir} was trained with a different setup ({'; '.join(diff)}); "
                         "use another output folder or delete the old runs")


def train_one(cfg: AblationConfig, scheme: str, seed: int, run_dir: Path,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train one run from scratch with evaluations from the start; returns what done.json holds."""
    from ...agent.config import PPOConfig, TrainConfig
    from ...agent.inference import LoadedPolicy
    from ...agent.obs_spec import describe_observation_space, spec_from_space
    from ...agent.trainer import Trainer
    from ...configio import config_to_dict
    from ...env.config import EnvConfig
    from ...env.scan_env import ScanNavEnv
    from ...env.starts import StartConfig
    from ...eval.evaluate import eval_env_config
    from ...eval.watch import append_row
    from ..train import make_envs

    env_cfg = EnvConfig(obs_mode=cfg.obs_mode, max_steps=cfg.max_steps, start=StartConfig(mode=scheme))
    train_cfg = TrainConfig(seed=seed, total_env_steps=cfg.total_env_steps, torch_threads=cfg.torch_threads,
                            checkpoint_every_updates=0, ppo=PPOConfig(horizon_steps=cfg.horizon_steps),
                            bf16=cfg.bf16)
    venv, save_fn, load_fn = make_envs(cfg.course, env_cfg, cfg.num_envs)
    eval_env = ScanNavEnv(venv.course, config=eval_env_config(env_cfg))
    run_config = {"course": cfg.course, "num_envs": cfg.num_envs, "env": config_to_dict(env_cfg),
                  "observation_space": describe_observation_space(venv.single_observation_space),
                  "ablation": {**config_to_dict(cfg), "scheme": scheme, "label": LABELS[scheme]}}
    trainer = Trainer(venv, train_cfg, run_dir, run_config=run_config, extra_state_fn=save_fn,
                      load_extra_state_fn=load_fn)
    policy = LoadedPolicy(trainer.model, spec_from_space(venv.single_observation_space),
                          source=f"{run_dir.name} (in training)", name=run_dir.name)

    def evaluate_now() -> None:
        from ...eval.evaluate import evaluate

        trainer.model.eval()  # no dropout/batch-norm today; eval mode keeps it right if that changes
        try:
            result, _ = evaluate(eval_env, policy.policy_fn(), cfg.eval_episodes, seed=cfg.eval_seed,
                                 controller=run_dir.name)
        finally:
            trainer.model.train()
        append_row(run_dir, {"update": trainer.update, "global_step": trainer.global_step,
                             "episodes": cfg.eval_episodes, "seed": cfg.eval_seed,
                             "success_rate": result.success_rate, "crash_rate": result.crash_rate,
                             "collision_rate": result.collision_rate, "timeout_rate": result.timeout_rate,
                             "mean_return": result.mean_return, "mean_steps": result.mean_steps,
                             "checkpoint": "in-process", "unix_time": round(time.time(), 1)})
        log(f"{run_dir.name} ({LABELS[scheme]}): update {trainer.update}/{cfg.num_updates} step "
            f"{trainer.global_step}: success from start {100 * result.success_rate:.0f}% "
            f"(crash {100 * result.crash_rate:.0f}%, timeout {100 * result.timeout_rate:.0f}%)")

    wall = cpu = 0.0
    try:
        evaluate_now()
        while trainer.global_step < cfg.total_env_steps:
            t0, c0 = time.perf_counter(), time.process_time()
            trainer.train(num_updates=1, final_checkpoint=False)
            wall += time.perf_counter() - t0  # training only: the evaluations are the ablation's overhead
            cpu += time.process_time() - c0
            if trainer.update % cfg.eval_every_updates == 0 or trainer.global_step >= cfg.total_env_steps:
                evaluate_now()
    finally:
        trainer.close()
        venv.close()
        eval_env.close()
    shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
    done = {"scheme": scheme, "label": LABELS[scheme], "seed": seed, "global_step": trainer.global_step,
            "updates": trainer.update, "train_wall_s": round(wall, 2), "train_cpu_s": round(cpu, 2),
            "steps_per_s": round(trainer.global_step / max(wall, 1e-9), 1)}
    tmp = run_dir / (DONE_JSON + ".tmp")
    tmp.write_text(json.dumps(done, indent=2) + "\n")
    tmp.replace(run_dir / DONE_JSON)  # atomic: a half-written done.json would skip an unfinished run
    log(f"{run_dir.name}: done, {trainer.global_step} steps in {wall:.0f} s ({done['steps_per_s']:.0f} steps/s)")
    return done
