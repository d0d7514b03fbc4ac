"""The online PPO learner of ``scannav ros node --learn`` (overview: :mod:`scannav.ros.online`).

It needs no ROS: it hooks into :attr:`scannav.ros.core.PolicyCore.listeners`
(flown steps) and, through the node, sees holds (:meth:`OnlineLearner.on_command`).

* **Episodes.** An onboard collision (or the goal) ends the episode
  (``terminated``); the next flown step starts a new one. A navigator's goal is
  its commanded target list: the node's "goal reached" hold ends the episode
  with the goal reward, and a new goal or path message cuts the step in flight
  (its reward would compare two different targets). A hold because of a
  collision (``--hold-on-collision``) ends it the same way; any other hold, a
  dropped event or a step gap longer than ``max_step_gap_s`` drops the step
  whose outcome was not seen, and GAE bootstraps across the cut (truncation).
* **Never blocking the control loop.** The listener only copies the
  observation into a bounded queue. A background thread (niced, with
  ``torch_threads`` intra-op threads so a core stays free) turns events into
  transitions, and every ``horizon_steps`` transitions computes values and GAE
  (:func:`scannav.ros.online.batch.build_batch`), runs :func:`scannav.agent.ppo.ppo_update`
  and swaps a deep copy of the new policy network into the acting wrapper
  (:class:`scannav.ros.online.acting.SamplingPolicy`).
* **On-policy.** Steps flown while an update runs used the previous weights;
  they keep the episode bookkeeping going but are not learned from (PPO's
  ratio and KL need the acting policy, and ``PPOBatch`` holds one log-std).
* **Checkpoints** go to ``run_dir/checkpoints/ckpt_<update>.pt`` with
  :func:`scannav.runs.save_checkpoint` (atomic) every ``checkpoint_every_updates``
  and on :meth:`OnlineLearner.close`, in the training format, so
  :func:`scannav.agent.inference.load_policy` (and the node) load them;
  ``episodes.csv`` and ``online.csv`` (one row per update, monotonic times) sit beside.
"""

from __future__ import annotations

import copy
import csv
import math
import os
import queue
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from scannav import runs
from scannav.agent.config import TrainConfig
from scannav.agent.networks import ActorCritic
from scannav.agent.normalize import RewardScaler
from scannav.agent.ppo import UpdateStats, ppo_update
from scannav.env import rewards as R

from ..core import HOLD, Command, StepRecord
from ..goal_input import GoalStatus
from ..safety import Pose
from .acting import Sample, SamplingPolicy
from .batch import Transition, build_batch
from .config import LearnerConfig
from .rewards import OnboardReward

COLLISION_HOLD_PREFIX = "onboard collision"
"""Start of :class:`~scannav.ros.core.PolicyCore`'s hold reason under ``hold_on_collision``."""
UPDATE_COLUMNS = ("update", "t_start_s", "t_end_s", "duration_s", "batch_steps", "steps_during_update",
                  "episodes", "mean_reward", "policy_loss", "value_loss", "kl", "kl_beta", "entropy")
"""Columns of ``online.csv`` (times on the monotonic clock, seconds)."""


@dataclass(frozen=True)
class UpdateRecord:
    """One online update (a row of ``online.csv``)."""

    update: int
    t_start_s: float
    """time.monotonic() when the update began (the same clock for every process on the host)."""
    t_end_s: float
    batch_steps: int
    steps_during_update: int
    """Flown steps the listener received while the update ran."""
    thread_id: int
    """threading.get_ident() of the thread that ran it."""
    stats: UpdateStats
    mean_reward: float


@dataclass
class _Pending:
    obs: dict
    pose: Pose
    sample: Sample
    time_s: float
    target: GoalStatus | None = None
    """A navigator's target at the decision (None without a goal input)."""


# ------------------------------------------------------------------------------------------ learner
class OnlineLearner:
    """Collects onboard transitions from a policy node and trains the policy with PPO in a background thread."""

    def __init__(self, model: ActorCritic, train_config: TrainConfig, run_dir: str | Path,
                 cfg: LearnerConfig = LearnerConfig(), *, image_hw: tuple[int, int] | None = None,
                 course=None, reward: R.RewardConfig | None = None, checkpoint: dict | None = None,
                 run_config: dict | None = None, log: Callable[[str, str], None] | None = None,
                 frame_stride: int = 1) -> None:
        """``model`` is trained in place (the acting copy is separate); ``checkpoint`` is the source checkpoint
        dict (optimizer, β, counters, reward scaler); ``run_config`` is saved with every checkpoint;
        ``frame_stride`` is the decisions between a frame-stacking policy's frames (its run's)."""
        self.cfg, self._log = cfg, log or (lambda level, msg: None)
        torch.set_num_threads(cfg.torch_threads)
        ck = checkpoint or {}
        p = train_config.ppo
        ppo = replace(p, horizon_steps=cfg.horizon_steps, update_epochs=cfg.update_epochs or p.update_epochs,
                      num_minibatches=cfg.num_minibatches or p.num_minibatches,
                      learning_rate=cfg.learning_rate or p.learning_rate, anneal_lr=False)
        self.train_config = replace(train_config, ppo=ppo, checkpoint_every_updates=cfg.checkpoint_every_updates,
                                    keep_checkpoints=cfg.keep_checkpoints)
        self.model = model.train()
        self.optimizer = torch.optim.Adam(model.parameters(), lr=ppo.learning_rate, eps=ppo.adam_eps)
        if ck.get("optimizer"):
            try:
                self.optimizer.load_state_dict(ck["optimizer"])
            except (ValueError, KeyError, RuntimeError) as e:
                self._log("warn", f"online learning: optimiser state not reusable, starting Adam afresh ({e})")
        for g in self.optimizer.param_groups:
            g["lr"] = ppo.learning_rate
        self.kl_beta = float(ck.get("kl_beta", ppo.kl_beta_init))
        self.base_counters = {k: int(ck.get("counters", {}).get(k, 0)) for k in ("update", "global_step", "episodes")}
        scaler_state = (ck.get("rollout") or {}).get("reward_scaler")
        self.scaler = RewardScaler(1, ppo.gamma) if ppo.normalize_reward else None
        self._scaler_envs = 1
        if self.scaler is not None and scaler_state is not None:
            self.scaler.rms.load_state_dict(scaler_state["rms"])
            self._scaler_envs = len(np.asarray(scaler_state["returns"]))
        seeds = np.random.SeedSequence(cfg.seed).spawn(2)
        self.rng = np.random.default_rng(seeds[1])  # minibatch shuffles (learner thread)
        acting = copy.deepcopy(model.policy).eval().requires_grad_(False)
        self.policy = SamplingPolicy(acting, model.obs_keys, image_hw, np.random.default_rng(seeds[0]),
                                     frame_stride=frame_stride)
        self.rewards = OnboardReward(reward or R.RewardConfig(), course)
        self.run_dir = Path(run_dir)
        self.run_config = dict(run_config or {})
        self.run_dir.mkdir(parents=True, exist_ok=True)
        runs.write_run_config(self.run_dir, {"train": self.train_config.to_dict(), **self.run_config})
        self._episode_log = runs.EpisodeLog(self.run_dir / "episodes.csv", R.TERMS)
        self._max_gap_s = cfg.max_step_gap_s or math.inf
        self._queue: queue.Queue = queue.Queue(cfg.queue_size or 4 * cfg.horizon_steps)
        self._seq = 0
        self.n_dropped_events = 0
        """Events lost to a full queue."""
        self.n_enqueued_steps = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self.busy = threading.Event()
        """Set while an update runs."""
        # Learner-thread state.
        self._last_seq = 0
        self._pending: _Pending | None = None
        self._new_episode = True
        self._ep = {"ret": 0.0, "len": 0, "terms": {t: 0.0 for t in R.TERMS}, "collision": False}
        self.transitions: list[Transition] = []
        """Current batch being filled (learner thread)."""
        self.episodes: list[dict] = []
        """Finished episodes (episodes.csv rows)."""
        self.updates: list[UpdateRecord] = []
        self.n_steps = 0
        """Flown steps processed."""
        self.n_stale = 0
        """Steps not learned from because the acting weights were older than the trained ones."""
        self.n_cut = 0
        """Steps dropped because their outcome was not seen (hold, gap, lost event)."""
        self._saved_updates = 0
        self.error: BaseException | None = None

    # ----- wiring ---------------------------------------------------------------------------------
    def attach(self, core) -> None:
        """Listen to a :class:`~scannav.ros.core.PolicyCore` serving :attr:`policy` (needs its onboard detector)."""
        if core.policy is not self.policy:
            raise ValueError("OnlineLearner.attach: the core must serve learner.policy (the sampling wrapper)")
        if not core.cfg.detect:
            raise ValueError("online learning needs the onboard detector for the collision reward (detect=True)")
        if self.cfg.max_step_gap_s is None:
            self._max_gap_s = 2.5 / core.cfg.rate_hz
        core.listeners.append(self.on_step)

    def start(self) -> "OnlineLearner":
        """Start the learner thread."""
        self._thread = threading.Thread(target=self._run, name="scannav-online-learner", daemon=True)
        self._thread.start()
        return self

    # ----- producers (tick thread): no torch work, only a copy into a bounded queue -----------------
    def on_step(self, record: StepRecord) -> None:
        """PolicyCore listener: queue one flown step with the sample it was flown with."""
        sample = self.policy.take(record.obs)
        obs = {k: np.array(v, copy=True) for k, v in record.obs.items()}
        det = record.command.detection
        self.n_enqueued_steps += 1
        self._put(("step", record.time_s, obs, record.pose, sample, bool(det is not None and det.collision),
                   record.command.goal))

    def on_command(self, now_s: float, cmd: Command) -> None:
        """Node command listener: holds end or cut the step in flight (flown commands come via :meth:`on_step`)."""
        if cmd.mode == HOLD:
            reached = cmd.goal is not None and cmd.goal.reached  # a navigator's "goal reached" hold
            self._put(("hold", now_s, cmd.reason, np.array(cmd.pos_world_m, dtype=np.float64), reached))

    def _put(self, event: tuple) -> None:
        self._seq += 1
        try:
            self._queue.put_nowait((self._seq,) + event)
        except queue.Full:
            self.n_dropped_events += 1  # the sequence gap tells the learner thread

    # ----- learner thread -------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            tid = threading.get_native_id()  # on Linux a thread id: only this thread is niced
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + self.cfg.nice)
        except (AttributeError, OSError):  # not Linux, or not permitted: run at normal priority
            pass
        while not self._stop.is_set():
            try:
                self.process_queued(block_s=0.05)
            except Exception as e:  # a learner bug must not take the node down: report and keep flying
                self.error = e
                self._log("error", f"online learner failed: {type(e).__name__}: {e}")
                self._stop.wait(1.0)

    def process_queued(self, block_s: float = 0.0) -> int:
        """Handle queued events (updating when a batch is full) in the calling thread; returns how many."""
        n = 0
        while True:
            try:
                ev = self._queue.get(timeout=block_s) if (block_s and n == 0) else self._queue.get_nowait()
            except queue.Empty:
                return n
            n += 1
            self._handle(ev)

    def _handle(self, ev: tuple) -> None:
        seq, kind, t = ev[0], ev[1], ev[2]
        if seq != self._last_seq + 1:
            self._cut()  # events were lost: what happened between is unknown
        self._last_seq = seq
        if kind == "hold":
            reason, pos, reached = ev[3], ev[4], ev[5]
            if self._pending is not None and reason.startswith(COLLISION_HOLD_PREFIX):
                self._outcome(pos, True, None)  # the hold replaced the next step: it ends the episode
            elif self._pending is not None and self._pending.target is not None and reached:
                self._outcome(pos, False, None, reached=True)  # the move reached the last waypoint
            else:
                self._cut()
            return
        _, _, _, obs, pose, sample, collision, target = ev
        self.n_steps += 1
        if self._pending is not None and t - self._pending.time_s > self._max_gap_s:
            self._cut()
        if (self._pending is not None and self._pending.target is not None
                and (target is None or target.received != self._pending.target.received)):
            self._cut()  # a new goal or path arrived: the step's reward would compare two targets
        if self._pending is not None:
            self._outcome(pose.pos_world_m, collision, obs)
        if self._new_episode:
            self.rewards.start_episode(pose)
            self._new_episode = False
        self._pending = _Pending(obs, pose, sample, t, target) if sample is not None else None
        if len(self.transitions) >= self.cfg.horizon_steps:
            self._update()

    def _cut(self) -> None:
        if self._pending is not None:
            self._pending = None
            self.n_cut += 1

    def _outcome(self, pos_now_m: np.ndarray, collision: bool, next_obs: dict | None, reached: bool = False) -> None:
        p = self._pending
        assert p is not None
        self._pending = None
        terms, terminated, goal = self.rewards.step(p.pose.pos_world_m, pos_now_m, collision, p.target, reached)
        raw = R.compose(terms)
        ep = self._ep
        ep["ret"] += raw
        ep["len"] += 1
        ep["collision"] |= bool(collision)
        for k, v in terms.items():
            ep["terms"][k] += v
        reward = raw
        if self.scaler is not None:
            reward = float(self.scaler(np.array([raw]), np.array([terminated]))[0])
        if p.sample.version == self.policy.version:
            self.transitions.append(Transition(p.obs, p.sample.action_raw, p.sample.logprob, p.sample.mean,
                                               p.sample.log_std, reward, terms, terminated, next_obs))
        else:
            self.n_stale += 1
        if terminated:
            self._end_episode(goal)

    def _end_episode(self, goal: bool) -> None:
        ep = self._ep
        row = {"global_step": self.base_counters["global_step"] + self.n_steps, "env_index": 0,
               "return": ep["ret"], "length": ep["len"], **{f"reward_{t}": v for t, v in ep["terms"].items()},
               "success": goal, "crash": False, "collision": ep["collision"], "start_kind": "online"}
        self.episodes.append(row)
        self._episode_log.append([row])
        self._ep = {"ret": 0.0, "len": 0, "terms": {t: 0.0 for t in R.TERMS}, "collision": False}
        self._new_episode = True

    def _update(self) -> None:
        trs, self.transitions = self.transitions, []
        t0, n0 = time.monotonic(), self.n_enqueued_steps
        self.busy.set()
        try:
            ppo = self.train_config.ppo
            batch, _, _ = build_batch(trs, self.model, ppo.gamma, ppo.gae_lambda)
            stats = ppo_update(self.model, self.optimizer, batch, self.kl_beta, ppo, self.rng)
            self.kl_beta = stats.kl_beta
            self.policy.swap(copy.deepcopy(self.model.policy).eval().requires_grad_(False))
        finally:
            self.busy.clear()
        rec = UpdateRecord(len(self.updates) + 1, t0, time.monotonic(), len(trs), self.n_enqueued_steps - n0,
                           threading.get_ident(), stats, float(np.mean([tr.reward for tr in trs])))
        self._write_update_row(rec)
        with self._cond:
            self.updates.append(rec)
            self._cond.notify_all()
        k = self.cfg.checkpoint_every_updates
        if k and rec.update % k == 0:
            self.save_checkpoint()

    def _write_update_row(self, r: UpdateRecord) -> None:
        path = self.run_dir / "online.csv"
        if not path.exists():
            runs.atomic_write_bytes(path, (",".join(UPDATE_COLUMNS) + "\n").encode())
        s = r.stats
        vals = (self.base_counters["update"] + r.update, r.t_start_s, r.t_end_s, r.t_end_s - r.t_start_s,
                r.batch_steps, r.steps_during_update, len(self.episodes), r.mean_reward, s.policy_loss, s.value_loss,
                s.kl, s.kl_beta, s.entropy)
        with open(path, "a", newline="") as f:
            csv.writer(f, lineterminator="\n").writerow([repr(v) if isinstance(v, float) else v for v in vals])

    # ----- results --------------------------------------------------------------------------------
    def wait_for_updates(self, n: int, timeout_s: float) -> bool:
        """Block until ``n`` updates are done (True) or ``timeout_s`` passes (False)."""
        with self._cond:
            return self._cond.wait_for(lambda: len(self.updates) >= n, timeout_s)

    def save_checkpoint(self) -> Path:
        """Write ``run_dir/checkpoints/ckpt_<update>.pt`` (atomic) in the training format; prune old ones."""
        c = self.base_counters
        n_up = len(self.updates)
        rollout = {"obs": None, "global_step": c["global_step"] + self.n_steps, "needs_reset_seed": None,
                   "reward_scaler": None if self.scaler is None else
                   {"returns": np.zeros(self._scaler_envs), "rms": self.scaler.rms.state_dict()}}
        extra = {"online": {"updates": n_up, "steps": self.n_steps, "stale_steps": self.n_stale,
                            "cut_steps": self.n_cut, "dropped_events": self.n_dropped_events}}
        path = runs.save_checkpoint(self.run_dir / "checkpoints" / runs.checkpoint_name(c["update"] + n_up), {
            "train_config": self.train_config.to_dict(), "run_config": self.run_config,
            "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(), "kl_beta": self.kl_beta,
            "counters": {"update": c["update"] + n_up, "global_step": c["global_step"] + self.n_steps,
                         "episodes": c["episodes"] + len(self.episodes)},
            "rng": {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state()},
            "rollout": rollout, "extra": extra})
        runs.prune_checkpoints(self.run_dir, self.cfg.keep_checkpoints)
        self._saved_updates = n_up
        return path

    def close(self, timeout_s: float = 60.0) -> Path | None:
        """Stop the thread (an update in progress finishes) and checkpoint unsaved updates; returns its path."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self._log("error", f"online learner did not stop within {timeout_s} s; no final checkpoint")
                return None
        return self.save_checkpoint() if len(self.updates) > self._saved_updates else None


# ------------------------------------------------------------------------------------- construction
def learn_run_dir_for(policy_path: str | Path) -> Path:
    """Default ``--learn-run-dir``: ``<run>/online`` for a run folder or one of its checkpoints,
    else ``<stem>_online`` beside the file."""
    p = Path(policy_path)
    if p.is_dir():
        return (p.parent if p.name == "checkpoints" else p) / "online"
    if p.parent.name == "checkpoints":
        return p.parent.parent / "online"
    return p.with_name(f"{p.stem}_online")


def learner_from_path(policy_path: str | Path, run_dir: str | Path | None = None,
                      cfg: LearnerConfig = LearnerConfig(), *, course=None, image_hw: tuple[int, int] = (64, 64),
                      log: Callable[[str, str], None] | None = None) -> OnlineLearner:
    """An :class:`OnlineLearner` for a torch checkpoint or run folder (ValueError for ONNX or a bad file).

    ``course``: a :class:`~scannav.world.course.Course`, a course name/YAML, or None (no area/goal
    reward; motivation along the initial heading). ``run_dir`` (default: the folder of a checkpoint
    this learner wrote, else :func:`learn_run_dir_for`) must not hold checkpoints unless the policy
    is one of them (then learning continues there).
    """
    from scannav.agent.inference import load_policy, resolve_checkpoint
    from scannav.configio import config_from_dict

    from ..policy import smoke_test

    p = Path(policy_path)
    if p.suffix.lower() == ".onnx":
        raise ValueError(f"--policy {p}: --learn needs a torch policy (a .pt checkpoint or a run folder); "
                         "an ONNX export cannot be trained")
    ckpt = resolve_checkpoint(p)
    loaded = load_policy(ckpt)
    data = runs.load_checkpoint(ckpt)
    if run_dir is None:  # a checkpoint this learner wrote continues in its own folder
        own_run = ckpt.parent.name == "checkpoints" and "online" in (loaded.run_config or {})
        run_dir = ckpt.parent.parent if own_run else learn_run_dir_for(p)
    run_dir = Path(run_dir)
    own = runs.list_checkpoints(run_dir)
    if own and ckpt.resolve().parent != (run_dir / "checkpoints").resolve():
        raise ValueError(f"--learn-run-dir {run_dir}: already holds checkpoints; pass --policy {run_dir} to "
                         "continue learning from them, or choose another folder")
    if isinstance(course, (str, Path)):
        from scannav.world.course_yaml import load_course

        course = load_course(course)
    env = loaded.run_config.get("env") if isinstance(loaded.run_config, dict) else None
    reward = (config_from_dict(R.RewardConfig, env["reward"], f"{ckpt}: run_config.env.reward")
              if isinstance(env, dict) and isinstance(env.get("reward"), dict) else R.RewardConfig())
    run_config = {**loaded.run_config,
                  "online": {"source": str(ckpt), "course": None if course is None else course.name}}
    if loaded.spec.height_px is not None:
        from scannav.agent.obs_spec import describe_spec

        run_config["observation_space"] = describe_spec(loaded.spec)  # a navigator's goal clip included
    learner = OnlineLearner(loaded.model, loaded.train_config or TrainConfig(), run_dir, cfg,
                            image_hw=loaded.image_hw, course=course, reward=reward, checkpoint=data,
                            run_config=run_config, log=log, frame_stride=loaded.spec.frame_stride)
    smoke_test(learner.policy, image_hw, str(p))
    return learner
