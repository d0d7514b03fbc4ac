"""Settings of learning after deployment and the ``scannav ros node --learn`` options (docs/ros.md).

The one home of the learn options: :mod:`scannav.ros.node` adds them to its
parser and turns them into a :class:`LearnerConfig`, :mod:`scannav.ros.online.learner`
runs with it. Neither torch nor ROS is imported here, so the node's parser
(``scannav ros node --help``) does not load torch.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass


@dataclass(frozen=True)
class LearnerConfig:
    """Online PPO settings; None fields take the checkpoint's training value."""

    horizon_steps: int = 128
    """Transitions per update (at 2 Hz, 64 s of flight)."""
    update_epochs: int | None = None
    """PPO epochs per update (None: the checkpoint's ``ppo.update_epochs``)."""
    num_minibatches: int | None = None
    """Minibatches per epoch (None: the checkpoint's)."""
    learning_rate: float | None = None
    """Adam learning rate (None: the checkpoint's)."""
    checkpoint_every_updates: int = 1
    """Write a checkpoint every K updates (0: only on close)."""
    keep_checkpoints: int = 3
    """Keep the newest this many checkpoints in the run folder (0: all)."""
    seed: int = 0
    """Seeds the action noise and the minibatch shuffles (two independent streams)."""
    torch_threads: int = 1
    """``torch.set_num_threads`` for the process: 1 leaves the other core to the control loop."""
    nice: int = 10
    """Niceness added to the learner thread (Linux), so the tick thread wins the CPU."""
    queue_size: int = 0
    """Bound of the event queue (0: 4 x horizon_steps); a full queue drops the event (a cut)."""
    max_step_gap_s: float | None = None
    """Longer gaps between flown steps cut the episode (None: 2.5 command periods of the core attached)."""

    def __post_init__(self) -> None:
        for name in ("horizon_steps", "torch_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"LearnerConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("update_epochs", "num_minibatches"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"LearnerConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("checkpoint_every_updates", "keep_checkpoints", "queue_size", "nice"):
            if getattr(self, name) < 0:
                raise ValueError(f"LearnerConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.learning_rate is not None and not self.learning_rate > 0:
            raise ValueError(f"LearnerConfig.learning_rate must be > 0, got {self.learning_rate}")
        if self.max_step_gap_s is not None and not self.max_step_gap_s > 0:
            raise ValueError(f"LearnerConfig.max_step_gap_s must be > 0, got {self.max_step_gap_s}")


LEARN_OPTIONS = ("learn_run_dir", "learn_horizon", "learn_epochs", "learn_minibatches", "learn_lr",
                 "checkpoint_every", "learn_seed", "learn_threads")
"""Destinations of the options that only make sense with ``--learn``."""


def add_learn_args(p: argparse.ArgumentParser) -> None:
    """Add ``--learn`` and its options to ``scannav ros node`` (docs/ros.md, "Learning after deployment")."""
    d = LearnerConfig()
    g = p.add_argument_group("learning after deployment (--learn)")
    g.add_argument("--learn", action="store_true",
                   help="sample actions and keep training the policy with PPO on onboard rewards (torch policy only)")
    g.add_argument("--learn-run-dir", default=None,
                   help="folder for the new checkpoints, episodes.csv and online.csv (default: <run>/online)")
    g.add_argument("--learn-horizon", type=int, default=None, help=f"steps per update (default {d.horizon_steps})")
    g.add_argument("--learn-epochs", type=int, default=None, help="PPO epochs per update (default: the checkpoint's)")
    g.add_argument("--learn-minibatches", type=int, default=None,
                   help="minibatches per epoch (default: the checkpoint's)")
    g.add_argument("--learn-lr", type=float, default=None, help="learning rate (default: the checkpoint's)")
    g.add_argument("--checkpoint-every", type=int, default=None,
                   help=f"checkpoint every K updates, and on shutdown (default {d.checkpoint_every_updates})")
    g.add_argument("--learn-seed", type=int, default=None,
                   help=f"seed of the action noise and minibatch shuffles (default {d.seed})")
    g.add_argument("--learn-threads", type=int, default=None,
                   help=f"torch threads of the node process (default {d.torch_threads}: a core stays free)")


def learn_requested(args: argparse.Namespace) -> bool:
    """True if ``--learn`` or any of its options was given (then :mod:`scannav.ros.online.learner`, and torch,
    are needed)."""
    return bool(args.learn) or any(getattr(args, o, None) is not None for o in LEARN_OPTIONS)


def learner_config_from_args(args) -> LearnerConfig | None:
    """The :class:`LearnerConfig` of ``--learn`` (None without it; options from :func:`add_learn_args`).

    ValueError for a learn option without ``--learn``, or ``--learn`` with ``--no-detect``.
    """
    given = [o for o in LEARN_OPTIONS if getattr(args, o, None) is not None]
    if not args.learn:
        if given:
            raise ValueError(f"--{given[0].replace('_', '-')} needs --learn")
        return None
    if args.no_detect:
        raise ValueError("--learn needs the onboard detector (the collision reward comes from it); drop --no-detect")
    d = LearnerConfig()
    pick = lambda name, default: default if getattr(args, name) is None else getattr(args, name)  # noqa: E731
    return LearnerConfig(horizon_steps=pick("learn_horizon", d.horizon_steps), update_epochs=args.learn_epochs,
                         num_minibatches=args.learn_minibatches, learning_rate=args.learn_lr,
                         checkpoint_every_updates=pick("checkpoint_every", d.checkpoint_every_updates),
                         seed=pick("learn_seed", d.seed), torch_threads=pick("learn_threads", d.torch_threads))
