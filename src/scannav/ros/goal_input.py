"""Goal input of a navigator policy: goal/path messages to waypoints, the current target, the goal vector.

Pure Python (numpy only, no ROS import): the messages are read by attribute
(``header.frame_id``, ``pose.position.x`` ...), so the conversions run on real
``geometry_msgs/PoseStamped`` and ``nav_msgs/Path`` messages and on stand-ins
in the unit tests alike.

A policy that reads the observation key ``goal`` (:data:`scannav.env.goal.GOAL_KEY`,
the body-frame unit vector to the current target plus its distance, as in
training) needs a target. The node takes it from two topics, and the newest
message of either replaces the current list:

* ``/{mav}/scan/goal`` (``geometry_msgs/PoseStamped``): a single target;
* ``/{mav}/scan/path`` (``nav_msgs/Path``): a list of waypoints, flown in
  order. An empty path clears the list (the node holds).

Only positions count (the orientation of a pose is ignored: the policy picks
its own heading). Every position must be in the world (odometry) frame the
node already flies in (``--world-frame``, default ``world``): the node does no
TF lookups, so a message with another ``frame_id`` (an empty one included) is
rejected as a whole, logged and counted in the diagnostics, and the current
list stays. In a ``Path`` the ``frame_id`` of the path's header must be the
world frame, and each pose's own ``frame_id`` must be empty or the world frame.

:class:`GoalInput` keeps the list and a one-drone
:class:`~scannav.env.goal.WaypointTracker`: the target advances when the drone
comes within ``reach_radius_m`` of it; once the last one is reached, the goal
is *reached* and the node holds until a new goal or path arrives.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from scannav.env.goal import (GOAL_DIM, GoalConfig, WaypointTracker, goal_observation, route_arclength_m,
                              validate_waypoints)

NONE, ACTIVE, REACHED, CLEARED = "none", "active", "reached", "cleared"
"""States of :class:`GoalStatus`: no target yet, flying to one, the last waypoint reached, list cleared."""

HOLD_REASONS = {NONE: "no goal yet", REACHED: "goal reached", CLEARED: "goal cleared"}
"""Hold reason (diagnostics message) of each state without a target."""


def _frame(frame_id: str) -> str:
    return str(frame_id).strip().lstrip("/")


def check_frame(frame_id: str, world_frame: str, what: str, allow_empty: bool = False) -> None:
    """ValueError unless ``frame_id`` names ``world_frame`` (a leading ``/`` is ignored)."""
    f, world = _frame(frame_id), _frame(world_frame)
    if not f:
        if allow_empty:
            return
        raise ValueError(f"{what}: header.frame_id is empty; goals must be given in the world (odometry) frame "
                         f"{world!r}")
    if f != world:
        raise ValueError(f"{what}: frame_id {frame_id!r} is not the world (odometry) frame {world!r}; the node does "
                         f"no TF lookups, so transform the goal into {world!r} first")


def _position(pose) -> list[float]:
    p = pose.position
    return [float(p.x), float(p.y), float(p.z)]


def waypoints_from_goal(msg, world_frame: str) -> np.ndarray:
    """The (1, 3) waypoint list of a ``geometry_msgs/PoseStamped`` goal (ValueError: wrong frame, not finite)."""
    check_frame(msg.header.frame_id, world_frame, "goal")
    try:
        return validate_waypoints([_position(msg.pose)])
    except ValueError as e:
        raise ValueError(f"goal: {e}") from None


def waypoints_from_path(msg, world_frame: str) -> np.ndarray:
    """The (K, 3) waypoint list of a ``nav_msgs/Path``; (0, 3) for an empty path (clears the list).

    ValueError for a wrong frame (the path's, or any pose's non-empty one) or a
    non-finite position, naming the pose.
    """
    check_frame(msg.header.frame_id, world_frame, "path")
    poses = list(msg.poses)
    if not poses:
        return np.zeros((0, 3))
    for k, ps in enumerate(poses):
        check_frame(ps.header.frame_id, world_frame, f"path pose {k}", allow_empty=True)
    try:
        return validate_waypoints([_position(ps.pose) for ps in poses])
    except ValueError as e:
        raise ValueError(f"path: {e}") from None


@dataclass(frozen=True)
class GoalStatus:
    """Where the navigator stands: reported in the diagnostics (``goal/*``)."""

    state: str
    """:data:`NONE`, :data:`ACTIVE`, :data:`REACHED` or :data:`CLEARED`."""
    index: int = 0
    """Index of the current target in the list (the last one once reached), 0-based."""
    count: int = 0
    """Waypoints in the list (0: none)."""
    target_world_m: np.ndarray | None = None
    """(3,) current target, world frame, metres (None without a list)."""
    distance_m: float = math.nan
    """Drone centre to the target, metres (NaN before a pose)."""
    source: str = ""
    """Which topic gave the list: ``goal`` or ``path`` (empty before any)."""
    received: int = 0
    """Goal/path messages accepted so far."""
    remaining_m: float = 0.0
    """Length of the list's polyline from the current target to its last waypoint, metres (0 at the last):
    with ``distance_m`` the path still to fly, the potential of the online motivation reward."""

    @property
    def has_target(self) -> bool:
        """True while there is a target to fly to."""
        return self.state == ACTIVE

    @property
    def reached(self) -> bool:
        """True once the last waypoint of the current list is reached."""
        return self.state == REACHED

    @property
    def hold_reason(self) -> str:
        """Why the node holds in this state (empty while flying)."""
        return HOLD_REASONS.get(self.state, "")

    def key_values(self) -> list[tuple[str, str]]:
        """The diagnostics entries, as (key, value) strings."""
        kv = [("goal/state", self.state), ("goal/reached", str(self.reached)),
              ("goal/waypoint_index", str(self.index)), ("goal/waypoints", str(self.count)),
              ("goal/source", self.source), ("goal/received", str(self.received))]
        if self.target_world_m is not None:
            kv.append(("goal/target_world_m", " ".join(f"{x:.3f}" for x in self.target_world_m)))
        kv.append(("goal/distance_m", f"{self.distance_m:.3f}"))
        return kv


def goal_config_of(policy) -> GoalConfig:
    """The :class:`GoalConfig` the policy was trained with, else the default.

    Looked up as ``policy.goal_config``, then in the run config
    (``run_config["env"]["goal"]``, as checkpoints and scannav ONNX exports
    record it); unknown or malformed entries fall back to the default values.
    """
    cfg = getattr(policy, "goal_config", None)
    if isinstance(cfg, GoalConfig):
        return cfg
    run_config = getattr(policy, "run_config", None) or {}
    env = run_config.get("env") if isinstance(run_config, dict) else None
    d = env.get("goal") if isinstance(env, dict) else None
    if isinstance(d, dict):
        known = {f for f in GoalConfig.__dataclass_fields__}
        try:
            return GoalConfig(**{k: v for k, v in d.items() if k in known})
        except (TypeError, ValueError):
            pass
    return GoalConfig()


class GoalInput:
    """The navigator's current waypoint list and target, thread-safe (messages arrive on rospy threads).

    ``reach_radius_m``: the target advances within this distance;
    ``max_distance_m``: the distance entry of the goal vector is clipped to it
    (training's ``GoalConfig.distance_limit_m``). The node feeds the goal vector
    without noise: noise is a training device.
    """

    def __init__(self, reach_radius_m: float, max_distance_m: float):
        if not (math.isfinite(reach_radius_m) and reach_radius_m > 0):
            raise ValueError(f"goal reach radius must be > 0 m, got {reach_radius_m}")
        if not (math.isfinite(max_distance_m) and max_distance_m > 0):
            raise ValueError(f"goal max distance must be > 0 m, got {max_distance_m}")
        self.reach_radius_m, self.max_distance_m = float(reach_radius_m), float(max_distance_m)
        self._lock = threading.Lock()
        self._tracker = WaypointTracker(1, self.reach_radius_m)
        self._state = NONE
        self._source = ""
        self._received = 0
        self._distance = math.nan

    def set_waypoints(self, waypoints: np.ndarray, source: str) -> GoalStatus:
        """Replace the list by ``waypoints`` (K, 3), world frame; K = 0 clears it. Returns the new status."""
        w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
        with self._lock:
            self._received += 1
            self._source = source
            self._distance = math.nan
            if len(w) == 0:
                self._state = CLEARED
            else:
                self._tracker.reset(0, w)
                self._state = ACTIVE
            return self._status()

    def update(self, pos_world_m: np.ndarray) -> GoalStatus:
        """Advance past the waypoints reached at ``pos_world_m`` (3,) and return the status."""
        pos = np.asarray(pos_world_m, dtype=np.float64).reshape(3)
        with self._lock:
            if self._state == ACTIVE:
                self._tracker.update(pos[None])
                if self._tracker.done[0]:
                    self._state = REACHED
            if self._state in (ACTIVE, REACHED):
                self._distance = float(np.linalg.norm(self._tracker.target()[0] - pos))
            return self._status()

    def status(self) -> GoalStatus:
        """The status as of the last :meth:`update` or :meth:`set_waypoints`."""
        with self._lock:
            return self._status()

    def _status(self) -> GoalStatus:
        if self._state in (NONE, CLEARED):
            return GoalStatus(self._state, 0, 0, None, math.nan, self._source, self._received)
        w = self._tracker.waypoints[0]
        i = int(self._tracker.index[0])
        s_m = route_arclength_m(w)
        remaining = float(s_m[-1] - s_m[i])
        return GoalStatus(self._state, i, len(w), w[i].copy(), self._distance, self._source, self._received,
                          remaining)

    def observation(self, pos_world_m: np.ndarray, rot_world_body: np.ndarray,
                    target_world_m: np.ndarray) -> np.ndarray:
        """The (4,) float32 goal vector of a drone at this pose toward ``target_world_m`` (as in training)."""
        out = goal_observation(np.asarray(pos_world_m)[None], np.asarray(rot_world_body)[None],
                               np.asarray(target_world_m)[None], self.max_distance_m)
        assert out.shape == (1, GOAL_DIM)
        return out[0]
