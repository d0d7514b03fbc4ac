"""``scannav ros node|sim ...``: registers the ROS sub-commands on the main CLI.

Importing this module must stay cheap and must not need ROS (``scannav.cli``
imports it for every command); the nodes and rospy are imported only when a
ROS command runs, and a missing ROS install gives one clear message. Each node
parses its own options (``scannav.ros.node.build_parser``,
``scannav.ros.sim_node.build_parser``).
"""

from __future__ import annotations

import argparse

from ..ros import INSTALL_HINT, ros_available


def _run(args: argparse.Namespace) -> int:
    if not ros_available():
        raise ValueError(INSTALL_HINT)
    if args.which == "node":
        from ..ros.node import main
    else:
        from ..ros.sim_node import main
    return main(args.rest)


def register(sub) -> None:
    """Add ``ros`` to the ``scannav`` sub-parsers; everything after ``node``/``sim`` goes to that node's parser."""
    p = sub.add_parser("ros", help="ROS 1 nodes: 'node' serves a policy, 'sim' runs the embedded world",
                       description="ROS 1 nodes. 'scannav ros node --help' / 'scannav ros sim --help' list options.")
    p.add_argument("which", choices=("node", "sim"), help="node: policy -> RotorS waypoints; sim: embedded world")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="options of the chosen node")
    p.set_defaults(func=_run)
