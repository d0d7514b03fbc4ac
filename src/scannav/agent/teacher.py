"""A privileged teacher for PPO: the scripted route follower's action at every state the policy visits.

Beyond the paper (§3 trains SCAN by PPO alone). On generated courses PPO from the onboard rewards
plateaus: the shipped generalist fails mostly at the first net or window wall that spans a wide hall,
where the -1 of a collision is the only signal that the opening was missed. The route is known in
simulation, and the privileged route follower (:class:`~scannav.eval.scripted.MoverAwareFollower`:
pure pursuit along the route, holding while a moving wall or net would cross it) flies every generated
course (tests/test_procgen.py: 300 of 300). Drone racing and high-speed flight in unknown forests are
learned the same way, from a privileged expert queried at the student's own states (DAgger; Ross et
al. 2011, Loquercio et al. 2021). Here the expert's action is a label, never executed: the rollout
stays on-policy, so PPO's ratios are unchanged, and
:func:`scannav.agent.ppo.imitation_loss` adds c_im · ||μ(s) - a_teacher(s)||^2 to the PPO loss
(``PPOConfig.imitation_coef``, decaying to 0 over ``PPOConfig.imitation_decay_steps``). The policy
still sees RGB-D only; the teacher's privileged pose, route and mover state never reach it.

:class:`RouteTeacher` reads the poses of a native vector env (a single-course
:class:`~scannav.env.vector_env.ScanNavVectorEnv`, or a :class:`~scannav.env.procgen_env.ProcgenVectorEnv`
whose sub-envs each fly their own course) after every step, so its labels belong to the observations
the step returned, including the reset observations of SAME_STEP autoreset.

**Labels only where the policy is about to collide** (``only_when_unsafe``, ``scannav train --imitate-when
unsafe``). A goal-blind policy cannot see which of two openings, or which side of a tree, the route takes,
so labels everywhere ask it for the route's choice when it has committed to another that flies just as well.
In this mode a label counts (weight 1) only where the policy's own deterministic action, held for
``horizon_steps`` actions, would bring the drone within ``margin_m`` of an obstacle (the onboard detector's
collision distance by default), moving walls and nets advanced on their schedule; elsewhere its weight is 0
and PPO alone decides (interventions, as in HG-DAgger, Kelly et al. 2019).

**Nearest-safe labels** (``label="nearest_safe"``, ``scannav train --imitate-label nearest-safe``). Even where
it intervenes, the route follower's action can ask a goal-blind policy to switch openings. This label is instead
the action nearest the policy's own that is safe over the same hold and gains at least half the route arc length
the best safe action gains (:func:`nearest_safe_action`): a minimal correction, as a safety filter's
projection onto the safe set, that leaves the policy's choice of opening alone. Arc length along the route is the
same through either opening, so the progress test does not pick one.

**Stalled policies** (``stall_gain_m``, ``scannav train --imitate-stall M``). Nearest-safe labels cured crashes
but the policy learned to hover instead: timeouts rose from 7% to 21% of the test courses at difficulty 0.5
(reports/notes.md). With ``stall_gain_m`` > 0 a label also counts where the policy's own action is safe but,
held, gains less than ``stall_gain_m`` of route arc length (a hover, a turn in place, a turn back into a dead end)
while the nearest-safe action gains at least :data:`STALL_FACTOR` times that; in front of a closed mover gap no
safe action gains, so no label asks the policy to go, and waiting stays PPO's to learn. Measured, it made both
policies worse (reports/notes.md, "Stall labels": a goal-blind policy cannot see where the route turns, and the
navigator was told to go where waiting was safer), so it is off by default and in no recipe.

**Movers' worst case** (``mover_worst_case``, ``scannav train --imitate-movers either``). The teacher knows which
way each moving wall and net travels; the policy sees one frame, which shows where a mover is but not where it
goes. Labels that depend on that direction ask for opposite actions at the same observation (a wall 1 m off the
route moving away: go; moving in: wait), and a single-frame policy can only average them: on the dynamic course
the navigator flies at full speed into walls as they slide over its crossing (reports/notes.md). In this mode
an action is safe only if it stays clear whichever way the movers go, so the label is a function of what one
frame shows: wait in front of a mover until its gap is wide enough to be crossed against the worst case.

**Labels in front of movers** (``mover_zone_m``, ``scannav train --imitate-mover-zone M``). A nearest-safe label
reacts to one hold (3 actions): it stops the policy just short of a wall that slides over its crossing, inside the
sweep the wall comes back through, and the drone cannot fly backwards (the minimum forward step is 0). Crossing a
mover is a plan: stop in front of its sweep, wait for the gap, then go, which is what the mover-aware route
follower flies (every generated course). In this mode every state within ``mover_zone_m`` of the box a moving
wall or net sweeps over its whole travel (:func:`mover_sweep_boxes_m`) is labelled (weight 1) with the mover-aware
follower's action, whatever the policy does there; elsewhere the unsafe test and its label are as above.
With ``mover_zone_label="hold"`` only the zone's states where the follower holds position are labelled this way,
gas -1 and no climb with the policy's own rotation: in front of movers the follower's labels differ from the
policy's actions mostly in heading and climb, a pure-pursuit style the policy need not copy, while the wait
itself is a small share of them (reports/notes.md, "Movers: where the navigator fails").
"""

from __future__ import annotations

import weakref

import numpy as np

from ..eval.scripted import HOLD_ACTION, MoverAwareFollower
from .config import IMITATION_LABELS, MOVER_ZONE_LABELS
from ..world.distance import primitive_sdf
from ..world.motion import MoverTable, advance_movers, mover_offsets_m


MOVER_WORST_CASE = ("the movers' true directions of travel and every mover's direction reversed at once: the "
                    "worst case of one mover within a hold's reach, not of every combination of several")
"""What ``mover_worst_case`` checks (the docstrings and README refer to it)."""


def held_actions_clearance_m(follower: MoverAwareFollower, pos_world_m: np.ndarray, yaw_rad: float,
                             actions: np.ndarray, horizon_steps: int, cutoff_m: float | None = None,
                             mover_worst_case: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(clearance (K,) m, end position (K, 3) world m) of each of K ``actions`` (K, 3), each clipped to [-1, 1]
    and held for ``horizon_steps`` actions from the pose.

    Each action is an ideal step (yaw, then forward and climb), sampled at the half and the end of each step;
    the clearance is the least distance from the drone centre to any surface (floors included) over those
    samples, with moving walls and nets advanced on their schedule (privileged state).

    ``cutoff_m``: only the clearances below it are needed (a safety test against a margin): each is then exact
    where it is below ``cutoff_m`` and some value >= ``cutoff_m`` (possibly inf) elsewhere. The distance to a
    primitive is 1-Lipschitz and no sample lies farther than ``horizon_steps`` full steps from the pose, so a
    static primitive farther than that reach plus ``cutoff_m`` from the pose cannot bring a sample below the
    cutoff and is left out of the queries (on generated courses nets alone are hundreds of strand boxes).

    ``mover_worst_case``: the least clearance over :data:`MOVER_WORST_CASE`. One frame shows where a wall or
    net is, not which way it goes, so a verdict that holds either way is one a single-frame policy can learn.
    """
    f, course = follower.flight, follower.course
    a = np.clip(np.asarray(actions, dtype=np.float64).reshape(-1, 3), -1.0, 1.0)
    k_n = len(a)
    fwd = f.min_forward_step_m + 0.5 * (a[:, 0] + 1.0) * (f.max_forward_step_m - f.min_forward_step_m)
    w = follower.world
    p0 = np.asarray(pos_world_m, dtype=np.float64)
    prims = None
    if cutoff_m is not None:
        reach_m = horizon_steps * float(np.hypot(max(f.max_forward_step_m, abs(f.min_forward_step_m)),
                                                 f.max_climb_step_m))
        near = primitive_sdf(course.geometry, p0[None])[0] <= reach_m + cutoff_m  # static primitives: exact
        prims = np.flatnonzero(near | (course.geometry.mover >= 0))  # movers: always kept
    p = np.repeat(p0[None], k_n, axis=0)
    yaw = np.full(k_n, float(yaw_rad))
    pts = []
    for _ in range(horizon_steps):
        yaw = yaw + a[:, 1] * f.max_yaw_step_rad
        step = np.stack([fwd * np.cos(yaw), fwd * np.sin(yaw), a[:, 2] * f.max_climb_step_m], axis=1)
        pts.append(np.stack([p + 0.5 * step, p + step], axis=1))   # (K, 2, 3)
        p = p + step
    if prims is not None and len(prims) == 0:  # nothing within reach
        return np.full(k_n, np.inf), p
    geometry = course.geometry
    cols = np.arange(len(geometry.mover)) if prims is None else prims
    moving = geometry.mover[cols] >= 0
    best = np.full(k_n, np.inf)
    if not moving.all():  # the static primitives do not move: one query for every step's points
        d = primitive_sdf(geometry, np.concatenate(pts).reshape(-1, 3), prims=cols[~moving]).min(axis=1)
        best = d.reshape(horizon_steps, k_n, 2).min(axis=(0, 2))
    if not moving.any():  # a course without movers: one scene for every step
        return best, p
    s0_m, dirs0 = w.mover_s_m[follower.i].copy(), w.mover_dir[follower.i].copy()
    count = int(w.action_count[follower.i])
    for sign in ((1.0, -1.0) if mover_worst_case else (1.0,)):  # only the movers' primitives per step and sign
        s_m, dirs = s0_m.copy(), sign * dirs0
        for k, step_pts in enumerate(pts):  # the movers' state after action count + k, as the follower predicts it
            s_m, dirs = advance_movers(follower.table, s_m, dirs, count + k, w.cfg.mover_every_n_actions)
            d = primitive_sdf(geometry, step_pts.reshape(-1, 3), mover_offsets_m(follower.table, s_m), cols[moving])
            best = np.minimum(best, d.min(axis=1).reshape(k_n, 2).min(axis=1))
    return best, p


def held_action_clearance_m(follower: MoverAwareFollower, pos_world_m: np.ndarray, yaw_rad: float,
                            action: np.ndarray, horizon_steps: int, mover_worst_case: bool = False) -> float:
    """Least distance (m) from the drone centre to any surface if ``action`` is held for ``horizon_steps``
    actions from the pose (:func:`held_actions_clearance_m` for one action)."""
    return float(held_actions_clearance_m(follower, pos_world_m, yaw_rad, action, horizon_steps,
                                          mover_worst_case=mover_worst_case)[0][0])


def mover_sweep_boxes_m(course) -> tuple[np.ndarray, np.ndarray]:
    """(lo (M, 3), hi (M, 3)) world m: per mover of ``course``, the axis-aligned box that its primitives cover
    over its whole travel (the hull of their boxes at both travel limits: a mover moves along a straight axis).
    A mover that moves no primitive gets an empty box (lo = +inf, hi = -inf)."""
    table = MoverTable.from_movers(course.movers)
    g = course.geometry
    lo, hi = np.full((table.m, 3), np.inf), np.full((table.m, 3), -np.inf)
    for s_m in (table.s_min_m, table.s_max_m):
        a_lo, a_hi = g.aabb_m(mover_offsets_m(table, s_m))
        for j in range(table.m):
            sel = g.mover == j
            if sel.any():
                lo[j] = np.minimum(lo[j], a_lo[sel].min(axis=0))
                hi[j] = np.maximum(hi[j], a_hi[sel].max(axis=0))
    return lo, hi


def box_distance_m(lo: np.ndarray, hi: np.ndarray, pos_world_m: np.ndarray) -> float:
    """Least Euclidean distance (m) from ``pos_world_m`` (3,) to the boxes ``lo``/``hi`` (M, 3); 0 inside one,
    inf for none (empty boxes, lo > hi, are never near)."""
    if len(lo) == 0:
        return float("inf")
    p = np.asarray(pos_world_m, dtype=np.float64)
    gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    d = np.sqrt(np.sum(gap ** 2, axis=1))
    d[np.any(lo > hi, axis=1)] = np.inf
    return float(d.min())


def candidate_actions(levels: int = 5) -> np.ndarray:
    """(levels^3, 3) float64: a grid of ``levels`` evenly spaced values in [-1, 1] per action dimension
    (gas, rotation, elevation), the nearest-safe teacher's candidates."""
    if levels < 2:
        raise ValueError(f"candidate_actions: levels must be >= 2, got {levels}")
    v = np.linspace(-1.0, 1.0, levels)
    return np.stack(np.meshgrid(v, v, v, indexing="ij"), axis=-1).reshape(-1, 3)


def nearest_safe_action(follower: MoverAwareFollower, pos_world_m: np.ndarray, yaw_rad: float,
                        student_action: np.ndarray, candidates: np.ndarray, horizon_steps: int, margin_m: float,
                        progress_share: float = 0.5, route_action: np.ndarray | None = None,
                        mover_worst_case: bool = False) -> np.ndarray:
    """The candidate action nearest (Euclidean, clipped actions) to the student's that is safe and makes progress.

    Safe: held for ``horizon_steps`` actions it stays ``margin_m`` clear of every surface
    (:func:`held_actions_clearance_m`). Progress: the gain of route arc length (``follower.follower.route``)
    at the hold's end; a candidate must make at least ``progress_share`` of the best safe candidate's gain.
    Arc length does not depend on which opening of a wall, or which side of a tree, a path takes, so the label
    keeps the student's own choice and only corrects it out of the collision. The candidates are ``candidates``
    (K, 3) plus the student's own action and the route follower's; with no safe candidate, the one with the
    most clearance. ``route_action``: the route follower's action at the pose, if already known.
    ``mover_worst_case``: safe whichever way the movers go (:func:`held_actions_clearance_m`).
    """
    return nearest_safe_choice(follower, pos_world_m, yaw_rad, student_action, candidates, horizon_steps,
                               margin_m, progress_share, route_action, mover_worst_case)[0]


def route_gain_m(follower: MoverAwareFollower, pos_world_m: np.ndarray, end_world_m: np.ndarray) -> np.ndarray:
    """(K,) route arc length (m) gained from ``pos_world_m`` to each hold's end ``end_world_m`` (K, 3):
    the projection onto ``follower.follower.route`` at the end minus that at the start (negative: backwards)."""
    route = follower.follower.route
    return route.project(np.asarray(end_world_m, dtype=np.float64).reshape(-1, 3)) - float(
        route.project(np.asarray(pos_world_m, dtype=np.float64)))


def nearest_safe_choice(follower: MoverAwareFollower, pos_world_m: np.ndarray, yaw_rad: float,
                        student_action: np.ndarray, candidates: np.ndarray, horizon_steps: int, margin_m: float,
                        progress_share: float = 0.5, route_action: np.ndarray | None = None,
                        mover_worst_case: bool = False) -> tuple[np.ndarray, float, bool]:
    """:func:`nearest_safe_action` with what it found: (the action (3,) float32, that action's held route gain
    in m, whether any candidate was safe)."""
    student = np.clip(np.asarray(student_action, dtype=np.float64), -1.0, 1.0)
    if route_action is None:
        route_action = follower.act_pose(np.asarray(pos_world_m, dtype=np.float64), yaw_rad)
    route_action = np.clip(np.asarray(route_action, dtype=np.float64), -1.0, 1.0)
    cand = np.concatenate([candidates, student[None], route_action[None]])
    clear, end = held_actions_clearance_m(follower, pos_world_m, yaw_rad, cand, horizon_steps, cutoff_m=margin_m,
                                          mover_worst_case=mover_worst_case)
    safe = clear >= margin_m
    gain = route_gain_m(follower, pos_world_m, end)
    if not safe.any():
        i = int(np.argmax(clear))
        return cand[i].astype(np.float32), float(gain[i]), False
    best_gain = float(gain[safe].max())
    ok = safe & (gain >= progress_share * best_gain) if best_gain > 0 else safe
    dist = np.sum((cand - student) ** 2, axis=1)
    dist[~ok] = np.inf
    i = int(np.argmin(dist))
    return cand[i].astype(np.float32), float(gain[i]), True


STALL_FACTOR = 2.0
"""A stalled policy's label counts only if it gains at least this many times ``stall_gain_m`` of route arc length:
the way on must be clearly open, not a hold that is barely better (a closed mover gap gives no label)."""


class RouteTeacher:
    """``teacher(student_actions)`` → (labels, weights): each sub-env's route-follower action (gas, rotation,
    elevation) now, (N, 3) float32, and its weight in the imitation loss, (N,) float32.

    ``envs``: a native scannav vector env (its ``task`` is a TaskBatch of N drones on one course, or a
    MultiCourseTask of N single-drone TaskBatches). Followers are built per course on first use and kept
    while that course's task lives (a MultiCourseTask reuses a course's task for the next sub-env that
    draws it, so a follower is rebuilt only for new courses).
    """

    def __init__(self, envs, only_when_unsafe: bool = False, horizon_steps: int = 3,
                 margin_m: float | None = None, label: str = "route", stall_gain_m: float = 0.0,
                 mover_worst_case: bool = False, mover_zone_m: float = 0.0,
                 mover_zone_label: str = "follower") -> None:
        """``margin_m`` None: the env's own onboard collision distance (``EnvConfig.detector.threshold_m``).
        ``label``: one of :data:`scannav.agent.config.IMITATION_LABELS`; ``"nearest_safe"`` needs
        ``only_when_unsafe``. ``stall_gain_m`` > 0 (needs ``"nearest_safe"``): also label where the policy's
        action is safe but, held for ``horizon_steps`` actions, gains less than ``stall_gain_m`` of route arc
        length while the nearest-safe label gains at least twice that (:data:`STALL_FACTOR`).
        ``mover_worst_case`` (needs ``only_when_unsafe``): both the unsafe test and the nearest-safe label's
        safety hold over :data:`MOVER_WORST_CASE`. ``mover_zone_m`` > 0 (needs ``only_when_unsafe``): every state
        within that distance of a mover's swept box (:func:`mover_sweep_boxes_m`) is labelled with the mover-aware
        route follower's action, weight 1. ``mover_zone_label`` (:data:`MOVER_ZONE_LABELS`): "follower" labels every
        state there so; "hold" only those where the follower holds (:data:`~scannav.eval.scripted.HOLD_ACTION`),
        with the policy's own rotation kept, and judges the others by the unsafe test."""
        if label not in IMITATION_LABELS:
            raise ValueError(f"RouteTeacher: label must be one of {IMITATION_LABELS}, got {label!r}")
        if label == "nearest_safe" and not only_when_unsafe:
            raise ValueError("RouteTeacher(label='nearest_safe') corrects unsafe actions only: it needs "
                             "only_when_unsafe=True")
        if not stall_gain_m >= 0 or (stall_gain_m > 0 and label != "nearest_safe"):
            raise ValueError(f"RouteTeacher: stall_gain_m must be >= 0 and needs label='nearest_safe' when > 0, "
                             f"got {stall_gain_m} with label={label!r}")
        if not (np.isfinite(mover_zone_m) and mover_zone_m >= 0):
            raise ValueError(f"RouteTeacher: mover_zone_m must be a finite distance >= 0 m, got {mover_zone_m}")
        if mover_zone_m > 0 and not only_when_unsafe:
            raise ValueError("RouteTeacher(mover_zone_m > 0) adds labels in front of movers to the unsafe ones: it "
                             "needs only_when_unsafe=True (otherwise every label counts already)")
        if mover_zone_label not in MOVER_ZONE_LABELS:
            raise ValueError(f"RouteTeacher: mover_zone_label must be one of {MOVER_ZONE_LABELS}, got "
                             f"{mover_zone_label!r}")
        if mover_zone_label != "follower" and mover_zone_m <= 0:
            raise ValueError(f"RouteTeacher(mover_zone_label={mover_zone_label!r}) says what is labelled in front of "
                             "movers: it needs mover_zone_m > 0")
        if mover_worst_case and not only_when_unsafe:
            raise ValueError("RouteTeacher(mover_worst_case=True) judges the policy's actions: it needs "
                             "only_when_unsafe=True")
        task = getattr(envs, "task", None)
        if task is None or not hasattr(task, "world"):
            raise ValueError(f"RouteTeacher needs a native scannav vector env (ScanNavVectorEnv or "
                             f"ProcgenVectorEnv), got {type(envs).__name__}")
        if margin_m is None:
            margin_m = envs.cfg.detector.threshold_m
        if horizon_steps < 1 or not margin_m > 0:
            raise ValueError(f"RouteTeacher: horizon_steps must be >= 1 and margin_m > 0, got {horizon_steps}, "
                             f"{margin_m}")
        self.envs, self.num_envs = envs, int(envs.num_envs)
        self.only_when_unsafe, self.horizon_steps, self.margin_m = bool(only_when_unsafe), int(horizon_steps), float(margin_m)
        self.flight = envs.cfg.world.flight
        self.label = label
        self.stall_gain_m = float(stall_gain_m)
        self.mover_worst_case = bool(mover_worst_case)
        self.mover_zone_m = float(mover_zone_m)
        self.mover_zone_label = mover_zone_label
        self._candidates = candidate_actions() if label == "nearest_safe" else None
        self.counts = {"labels": 0, "unsafe": 0, "stalled": 0, "mover_zone": 0}
        """Labels judged, and those given weight 1 because the policy's action was unsafe or stalled or the drone
        was in front of a mover (``mover_zone_m``), since :meth:`take_counts` last ran."""
        self._multi = hasattr(task, "tasks")
        # Keyed by the sub-task object itself (weakly): a freed task's id may be reused by a new course's.
        self._followers: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._sweeps: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # task -> its movers' swept boxes

    def _in_mover_zone(self, task, pos_world_m: np.ndarray) -> bool:
        """Whether ``pos_world_m`` is within ``mover_zone_m`` of a swept box of ``task``'s course's movers."""
        boxes = self._sweeps.get(task)
        if boxes is None:
            boxes = self._sweeps[task] = mover_sweep_boxes_m(task.course)
        return box_distance_m(*boxes, pos_world_m) <= self.mover_zone_m

    def _follower(self, task, index: int) -> MoverAwareFollower:
        per_task = self._followers.get(task)
        if per_task is None:
            per_task = self._followers[task] = {}
        f = per_task.get(index)
        if f is None:
            # index into the task's own WorldBatch (0 for a MultiCourseTask's single-drone sub-tasks).
            f = per_task[index] = MoverAwareFollower(task.course, task.world, self.flight, index=index)
        return f

    def __call__(self, student_actions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(labels (N, 3) float32, weights (N,) float32) for the current observations.

        ``student_actions`` (N, 3): the policy's deterministic actions there, needed with ``only_when_unsafe``
        (weights 1 where holding them comes within ``margin_m`` of an obstacle, or where the drone is in front of
        a mover with ``mover_zone_m`` > 0, else 0); otherwise every weight is 1.
        """
        if self.only_when_unsafe and student_actions is None:
            raise ValueError("RouteTeacher(only_when_unsafe=True) needs the policy's actions to judge them")
        task = self.envs.task
        pos, yaw = task.world.pos_world_m, task.world.yaw_rad
        out = np.empty((self.num_envs, 3), dtype=np.float32)
        weight = np.ones(self.num_envs, dtype=np.float32)
        for i in range(self.num_envs):
            sub = task.tasks[i] if self._multi else task
            f = self._follower(sub, 0) if self._multi else self._follower(task, i)
            p = pos[i].copy()
            out[i] = f.act_pose(p, float(yaw[i]))
            if self.only_when_unsafe and self.mover_zone_m > 0 and self._in_mover_zone(sub, p):
                if self.mover_zone_label == "follower":
                    self.counts["mover_zone"] += 1  # weight 1 (set above): the mover-aware follower's plan
                    continue
                if np.array_equal(out[i], HOLD_ACTION):
                    # Wait, as the follower does, but face where the policy chose: at gas -1 the step is 0 m,
                    # so the rotation turns the view only.
                    out[i, 1] = np.clip(student_actions[i][1], -1.0, 1.0)
                    self.counts["mover_zone"] += 1
                    continue
            if self.only_when_unsafe:
                clear, end = held_actions_clearance_m(f, p, float(yaw[i]), student_actions[i], self.horizon_steps,
                                                      cutoff_m=self.margin_m, mover_worst_case=self.mover_worst_case)
                unsafe = bool(clear[0] < self.margin_m)
                weight[i] = float(unsafe)
                self.counts["unsafe"] += int(unsafe)
                if self.label != "nearest_safe":
                    continue
                stalled = (not unsafe and self.stall_gain_m > 0
                           and float(route_gain_m(f, p, end)[0]) < self.stall_gain_m)
                if unsafe or stalled:
                    label, gain, any_safe = nearest_safe_choice(f, p, float(yaw[i]), student_actions[i],
                                                                self._candidates, self.horizon_steps, self.margin_m,
                                                                route_action=out[i],
                                                                mover_worst_case=self.mover_worst_case)
                    out[i] = label
                    if stalled and any_safe and gain >= STALL_FACTOR * self.stall_gain_m:
                        weight[i] = 1.0
                        self.counts["stalled"] += 1
        self.counts["labels"] += self.num_envs
        return out, weight

    def take_counts(self) -> dict[str, int]:
        """:attr:`counts` so far, and zero them (the trainer logs the shares once per update)."""
        c, self.counts = self.counts, {k: 0 for k in self.counts}
        return c
