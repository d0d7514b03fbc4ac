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
