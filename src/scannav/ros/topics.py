"""RotorS-style topic names, all configurable (pure Python, no ROS import).

Names are templates in which ``{mav}`` is replaced by the vehicle name
(RotorS' default namespace convention, e.g. ``/pelican/command/pose``).
The defaults follow RotorS (paper §4: "the topics provided by RotorS package")
for the controller inputs, odometry and camera, and add a ``scan/`` namespace
for what SCAN itself publishes (onboard obstacle distance, collision flag,
diagnostics) and a ``sim/`` one for the embedded simulator's extras.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields, replace
from typing import Iterable


@dataclass(frozen=True)
class Topics:
    """Topic name templates; :meth:`resolve` fills in ``{mav}``."""

    mav: str = "pelican"
    """Vehicle name (RotorS namespace); an AscTec Pelican as in the paper."""
    rgb: str = "/{mav}/camera/rgb/image_raw"
    """``sensor_msgs/Image`` colour stream (rgb8/bgr8/rgba8/bgra8)."""
    depth: str = "/{mav}/camera/depth/image_raw"
    """``sensor_msgs/Image`` depth stream (32FC1 metres or 16UC1 millimetres)."""
    camera_info: str = "/{mav}/camera/depth/camera_info"
    """``sensor_msgs/CameraInfo`` of the depth stream (intrinsics used by the detector)."""
    odometry: str = "/{mav}/odometry_sensor1/odometry"
    """``nav_msgs/Odometry`` of the body in the world frame."""
    command_pose: str = "/{mav}/command/pose"
    """``geometry_msgs/PoseStamped`` waypoint for the low-level controller."""
    command_trajectory: str = "/{mav}/command/trajectory"
    """``trajectory_msgs/MultiDOFJointTrajectory`` waypoint (one point) for the low-level controller."""
    obstacle_distance: str = "/{mav}/scan/obstacle_distance"
    """``std_msgs/Float32`` onboard obstacle distance, metres (inf: no obstacle point)."""
    collision: str = "/{mav}/scan/collision"
    """``std_msgs/Bool`` onboard collision flag (paper §3)."""
    diagnostics: str = "/{mav}/scan/diagnostics"
    """``diagnostic_msgs/DiagnosticArray``: mode (fly/hold and why), action, reward terms, latency."""
    goal: str = "/{mav}/scan/goal"
    """``geometry_msgs/PoseStamped`` to a navigator policy node: fly to this point (world frame)."""
    path: str = "/{mav}/scan/path"
    """``nav_msgs/Path`` to a navigator policy node: fly these waypoints in order (world frame); the sim node
    can publish its course's waypoints here."""
    gt_collision: str = "/{mav}/sim/ground_truth_collision"
    """``std_msgs/Bool`` from the sim node: ground-truth contact (not used by the policy node)."""
    reset: str = "/{mav}/sim/reset"
    """``std_msgs/Empty`` to the sim node: put the drone back at the course start."""

    def resolve(self, name: str) -> str:
        """The concrete topic for field ``name``, e.g. ``resolve("command_pose")``."""
        if name == "mav" or name not in {f.name for f in fields(self)}:
            raise ValueError(f"unknown topic {name!r}")
        template = getattr(self, name)
        try:
            return template.format(mav=self.mav)
        except (KeyError, IndexError) as e:
            raise ValueError(f"topic template {name}={template!r} may only use {{mav}}") from e


def add_topic_args(parser: argparse.ArgumentParser, names: tuple[str, ...]) -> None:
    """Add ``--mav`` and one ``--<name>-topic`` option per name (dashes for underscores)."""
    d = Topics()
    parser.add_argument("--mav", default=d.mav, help=f"vehicle name filling {{mav}} in topics (default: {d.mav})")
    for n in names:
        parser.add_argument(f"--{n.replace('_', '-')}-topic", dest=f"topic_{n}", default=getattr(d, n),
                            help=f"(default: {getattr(d, n)})")


def topics_from_args(args: argparse.Namespace) -> Topics:
    """The :class:`Topics` given by :func:`add_topic_args` options."""
    kw = {f.name: getattr(args, f"topic_{f.name}") for f in fields(Topics) if hasattr(args, f"topic_{f.name}")}
    return replace(Topics(), mav=args.mav, **kw)


def stop_and_unregister(stop, thread, subscribers: Iterable, publishers: Iterable) -> None:
    """A node's shutdown: set the ``stop`` event, join its ``thread`` (None: none started) for up to 2 s, then
    unregister every subscriber and every publisher that is not None (duck-typed ``unregister()``, so no ROS
    import here)."""
    stop.set()
    if thread is not None:
        thread.join(timeout=2.0)
    for s in subscribers:
        s.unregister()
    for p in publishers:
        if p is not None:
            p.unregister()
