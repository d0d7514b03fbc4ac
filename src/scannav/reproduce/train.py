"""Training runs for ``scannav train`` (paper §3, Algorithm 1): the run folder, the envs, the loop.

A run folder ``<runs-dir>/<name>/`` holds config.json, TensorBoard events,
episodes.csv and atomic checkpoints (see :mod:`scannav.runs`). Checkpoints
carry the full env state (every drone, mover, RNG and the CSS table), so a
resumed run continues bit-identically. :func:`train_loop` turns Ctrl-C or
SIGTERM into a checkpoint and a clean exit.

Two backends step the envs: "local" (one native vector env in this process, the default; it
imports nothing from Ray) and "ray" (rollout workers as Ray actors, the learner here; see
:mod:`scannav.agent.ray_backend`). config.json says which under ``backend`` for Ray runs.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from ..configio import config_from_dict, config_to_dict
from ..env.factory import PROCGEN


def make_envs(course: str, env_cfg, num_envs: int, procgen=None):
    """The native vector env (on generated courses when ``course == "procgen"``, configured by ``procgen``,
    a :class:`~scannav.env.procgen_env.ProcgenEnvConfig`), and the hooks that put its full state into checkpoints."""
    from ..env.factory import make_vector_env

    venv = make_vector_env(course, env_cfg, num_envs, procgen)

    def load(extra: dict) -> bool:
        if "env_state" not in extra:
            return False
        venv.load_state_dict(extra["env_state"])
        return True

    return venv, (lambda: {"env_state": venv.state_dict()}), load


def check_new_run(run_dir: Path) -> None:
    """ValueError if ``run_dir`` already holds checkpoints (a fresh run must not overwrite one)."""
    from .. import runs

    if runs.list_checkpoints(run_dir):
        raise ValueError(f"run {run_dir} already exists; pass --resume to continue it or choose another --name")


def _ray_collector(course: str, env_cfg, train_cfg, ray_cfg, procgen):
    try:
        from ..agent.ray_backend import RayRolloutCollector  # the only place the CLI reaches Ray
    except ModuleNotFoundError as e:
        if e.name != "ray":
            raise
        raise ValueError("--backend ray needs Ray: pip install 'scannav[ray]'") from e

    return RayRolloutCollector(course, env_cfg, train_cfg, ray_cfg, procgen)


def _backend_entry(ray_cfg) -> dict:
    return {"name": "ray", "workers": ray_cfg.workers, "envs_per_worker": ray_cfg.envs_per_worker,
            "worker_cpus": ray_cfg.worker_cpus, "worker_threads": ray_cfg.worker_threads}


def new_trainer(run_dir: Path, course: str, num_envs: int, env_cfg, train_cfg, procgen=None, ray_cfg=None,
                init_from: str | Path | None = None):
    """A :class:`~scannav.agent.trainer.Trainer` for a fresh run in ``run_dir`` (see :func:`check_new_run`).

    ``ray_cfg`` (a :class:`~scannav.agent.config.RayConfig`): the Ray backend, whose N*K envs replace ``num_envs``.
    ``init_from``: a checkpoint whose networks initialise this run's (:mod:`scannav.agent.warm_start`)."""
    trainer = _new_trainer(run_dir, course, num_envs, env_cfg, train_cfg, procgen, ray_cfg, init_from)
    if init_from is not None:
        from ..agent.warm_start import warm_start

        try:
            warm_start(trainer, init_from)
        except BaseException:
            trainer.close()
            raise
    return trainer


def _new_trainer(run_dir, course, num_envs, env_cfg, train_cfg, procgen, ray_cfg, init_from):
    from ..agent.trainer import Trainer

    check_new_run(run_dir)
    if course == PROCGEN and procgen is None:
        from ..env.procgen_env import ProcgenEnvConfig

        procgen = ProcgenEnvConfig()
    if ray_cfg is not None:
        num_envs = ray_cfg.workers * ray_cfg.envs_per_worker
    run_config = {"course": course, "num_envs": num_envs, "env": config_to_dict(env_cfg)}
    if course == PROCGEN:
        run_config["procgen"] = config_to_dict(procgen)
    if init_from is not None:
        run_config["init_from"] = str(init_from)  # provenance only: resume loads the run's own checkpoints
    if ray_cfg is None:
        venv, save_fn, load_fn = make_envs(course, env_cfg, num_envs, procgen)
        return Trainer(venv, train_cfg, run_dir, run_config=run_config,
                       extra_state_fn=save_fn, load_extra_state_fn=load_fn)
    collector = _ray_collector(course, env_cfg, train_cfg, ray_cfg, procgen)
    try:
        return Trainer(None, train_cfg, run_dir, run_config={**run_config, "backend": _backend_entry(ray_cfg)},
                       extra_state_fn=collector.extra_state, load_extra_state_fn=collector.load_extra_state,
                       collector=collector)
    except BaseException:
        collector.close()
        raise


def resume_trainer(run_dir: Path, total_env_steps: int, torch_threads: int | None, *, device: str | None = None,
                   amp: str | None = None, backend: str | None = None, ray_options: dict | None = None):
    """The :class:`~scannav.agent.trainer.Trainer` of ``run_dir``'s newest checkpoint, its envs rebuilt from
    config.json (``torch_threads``, ``device``, ``amp`` None: the run's own).

    ``backend`` None: the run's own ("local", or "ray" with its saved workers x envs per worker);
    ``ray_options``: :class:`~scannav.agent.config.RayConfig` fields that replace the saved ones (None
    values are ignored). Another backend or layout than the checkpoint's continues with fresh episodes."""
    from .. import runs
    from ..agent.config import RayConfig
    from ..agent.trainer import Trainer
    from ..env.config import EnvConfig

    if not runs.list_checkpoints(run_dir):
        raise ValueError(f"--resume: no checkpoint in {run_dir}")
    cfg = runs.read_run_config(run_dir)
    env_cfg = config_from_dict(EnvConfig, cfg["env"], where=f"{run_dir}/config.json: env")
    procgen = None
    if cfg["course"] == PROCGEN:
        from ..env.procgen_env import ProcgenEnvConfig

        procgen = config_from_dict(ProcgenEnvConfig, cfg.get("procgen", {}), where=f"{run_dir}/config.json: procgen")
    saved = cfg.get("backend", {"name": "local"})
    name = backend or saved.get("name", "local")
    if name != saved.get("name", "local"):
        import warnings

        warnings.warn(f"--resume: {run_dir} ran on the {saved.get('name', 'local')} backend and continues on the "
                      f"{name} backend, with fresh episodes (not bit-identically)", stacklevel=2)
    common = dict(total_env_steps=total_env_steps, torch_threads=torch_threads, device=device, amp=amp)
    if name == "local":
        venv, save_fn, load_fn = make_envs(cfg["course"], env_cfg, int(cfg["num_envs"]), procgen)
        update = {"backend": {"name": "local"}} if "backend" in cfg else None
        return Trainer.resume(venv, run_dir, extra_state_fn=save_fn, load_extra_state_fn=load_fn,
                              run_config_update=update, **common)
    opts = {k: v for k, v in (ray_options or {}).items() if v is not None}
    workers = int(opts.pop("workers", saved.get("workers", 1)))
    per = int(opts.pop("envs_per_worker", saved.get("envs_per_worker", max(1, int(cfg["num_envs"]) // workers))))
    for key in ("worker_cpus", "worker_threads"):  # the run's own unless given
        if key not in opts and key in saved:
            opts[key] = saved[key]
    ray_cfg = RayConfig(workers=workers, envs_per_worker=per, **opts)
    data_cfg = runs.load_checkpoint(runs.latest_checkpoint(run_dir))["train_config"]
    from ..agent.config import TrainConfig

    train_cfg = TrainConfig.from_dict(data_cfg, where=f"{run_dir}: train_config")
    collector = _ray_collector(cfg["course"], env_cfg, train_cfg, ray_cfg, procgen)
    try:
        return Trainer.resume(None, run_dir, extra_state_fn=collector.extra_state,
                              load_extra_state_fn=collector.load_extra_state, collector=collector,
                              run_config_update={"backend": _backend_entry(ray_cfg),
                                                 "num_envs": workers * per}, **common)
    except BaseException:
        collector.close()
        raise


SHOWN = ("charts/steps_per_s", "episode/return", "episode/success")
"""Metrics shown on the progress bar (names as the trainer logs them)."""


def train_loop(trainer, run_dir: Path, no_progress: bool) -> int:
    """Train to ``trainer.config.total_env_steps`` with a progress bar (``no_progress``: a log line every
    10 updates); Ctrl-C or SIGTERM finishes the current update. Always checkpoints and closes the trainer."""
    from tqdm import tqdm

    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True  # finish the current update, then checkpoint and exit

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    total = trainer.config.total_env_steps
    bar = tqdm(total=total, initial=trainer.global_step, unit="step", disable=no_progress, dynamic_ncols=True)
    t0, last = time.perf_counter(), trainer.global_step
    metrics: dict = {}
    try:
        while trainer.global_step < total and not stop["flag"]:
            if not trainer.train(num_updates=1, callback=metrics.update, final_checkpoint=False):
                break
            bar.update(trainer.global_step - last)
            last = trainer.global_step
            post = {k.split("/")[-1]: f"{v:.3g}" for k, v in metrics.items() if k in SHOWN}
            bar.set_postfix(post, refresh=False)
            if no_progress and trainer.update % 10 == 0:
                print(f"update {trainer.update} step {trainer.global_step}/{total} {post}", flush=True)
    finally:
        bar.close()
        for s, h in old.items():
            signal.signal(s, h)
        try:
            ck = trainer.save_checkpoint()
        finally:
            trainer.close()
            close = getattr(trainer.collector, "close", None)  # the Ray backend's workers (the local envs: none)
            if close is not None:
                close()
    wall = time.perf_counter() - t0
    why = "interrupted" if stop["flag"] else "finished"
    print(f"{why}: {trainer.global_step} steps, {wall:.0f} s; checkpoint {ck}; run folder {run_dir.resolve()}")
    return 0
