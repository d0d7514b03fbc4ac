"""``scannav ros node|sim ...``: registers the ROS sub-commands on the main CLI.

Importing this module must stay cheap and must not need ROS (``scannav.cli``
imports it for every command); the nodes and rospy are imported only when a
ROS command runs, and a missing ROS install gives one clear message.
"""

from __future__ import annotations

import argparse

INSTALL_HINT = "ROS 1 is not importable from this Python; run: bash scripts/install_ros.sh .venv"


def ros_available() -> bool:
    """True if rospy and the message packages the nodes use can be imported."""
    try:
        import diagnostic_msgs.msg  # noqa: F401
        import geometry_msgs.msg  # noqa: F401
        import nav_msgs.msg  # noqa: F401
        import rospy  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
        import tf2_msgs.msg  # noqa: F401
        import trajectory_msgs.msg  # noqa: F401
    except ImportError:
        return False
    return True


def _run(args: argparse.Namespace) -> int:
    if not ros_available():
        raise ValueError(INSTALL_HINT)
    if args.which == "node":
        from .node import main
    else:
        from .sim_node import main
    return main(args.rest)


def register(sub) -> None:
    """Add ``ros`` to the ``scannav`` sub-parsers; everything after ``node``/``sim`` goes to that node's parser."""
    p = sub.add_parser("ros", help="ROS 1 nodes: 'node' serves a policy, 'sim' runs the embedded world",
                       description="ROS 1 nodes. 'scannav ros node --help' / 'scannav ros sim --help' list options.")
    p.add_argument("which", choices=("node", "sim"), help="node: policy -> RotorS waypoints; sim: embedded world")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="options of the chosen node")
    p.set_defaults(func=_run)


# ----- ``scannav ros node --learn`` options (scannav.ros.online); here because the parser must not import torch
LEARN_DEFAULTS = {"horizon_steps": 128, "checkpoint_every_updates": 1, "seed": 0, "torch_threads": 1}
"""Defaults of :class:`scannav.ros.online.LearnerConfig` that the help text shows."""
LEARN_OPTIONS = ("learn_run_dir", "learn_horizon", "learn_epochs", "learn_minibatches", "learn_lr",
                 "checkpoint_every", "learn_seed", "learn_threads")
"""Destinations of the options that only make sense with ``--learn``."""


def add_learn_args(p: argparse.ArgumentParser) -> None:
    """Add ``--learn`` and its options to ``scannav ros node`` (docs/ros.md, "Learning after deployment")."""
    d = LEARN_DEFAULTS
    g = p.add_argument_group("learning after deployment (--learn)")
    g.add_argument("--learn", action="store_true",
                   help="sample actions and keep training the policy with PPO on onboard rewards (torch policy only)")
    g.add_argument("--learn-run-dir", default=None,
                   help="folder for the new checkpoints, episodes.csv and online.csv (default: <run>/online)")
    g.add_argument("--learn-horizon", type=int, default=None, help=f"steps per update (default {d['horizon_steps']})")
    g.add_argument("--learn-epochs", type=int, default=None, help="PPO epochs per update (default: the checkpoint's)")
    g.add_argument("--learn-minibatches", type=int, default=None,
                   help="minibatches per epoch (default: the checkpoint's)")
    g.add_argument("--learn-lr", type=float, default=None, help="learning rate (default: the checkpoint's)")
    g.add_argument("--checkpoint-every", type=int, default=None,
                   help=f"checkpoint every K updates, and on shutdown (default {d['checkpoint_every_updates']})")
    g.add_argument("--learn-seed", type=int, default=None,
                   help=f"seed of the action noise and minibatch shuffles (default {d['seed']})")
    g.add_argument("--learn-threads", type=int, default=None,
                   help=f"torch threads of the node process (default {d['torch_threads']}: a core stays free)")


def learn_requested(args: argparse.Namespace) -> bool:
    """True if ``--learn`` or any of its options was given (then scannav.ros.online, and torch, are needed)."""
    return bool(args.learn) or any(getattr(args, o, None) is not None for o in LEARN_OPTIONS)
