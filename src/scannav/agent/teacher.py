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
"""

from __future__ import annotations

import weakref

import numpy as np

from ..eval.scripted import MoverAwareFollower
from ..world.distance import primitive_sdf
from ..world.motion import advance_movers, mover_offsets_m


def held_action_clearance_m(follower: MoverAwareFollower, pos_world_m: np.ndarray, yaw_rad: float,
                            action: np.ndarray, horizon_steps: int) -> float:
    """Least distance (m) from the drone centre to any surface (floors included) if ``action`` (clipped to [-1, 1]) is
    held for ``horizon_steps`` actions from the pose, each action an ideal step (yaw, then forward and climb),
    sampled at the half and the end of each step; movers advance on their schedule (privileged state)."""
    f, course = follower.flight, follower.course
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    fwd = f.min_forward_step_m + 0.5 * (a[0] + 1.0) * (f.max_forward_step_m - f.min_forward_step_m)
    w = follower.world
    movers = follower.table.m > 0
    if movers:
        s_m, d = w.mover_s_m[follower.i].copy(), w.mover_dir[follower.i].copy()
        count = int(w.action_count[follower.i])
    p, yaw, pts = np.asarray(pos_world_m, dtype=np.float64).copy(), float(yaw_rad), []
    for _ in range(horizon_steps):
        yaw += a[1] * f.max_yaw_step_rad
        step = np.array([fwd * np.cos(yaw), fwd * np.sin(yaw), a[2] * f.max_climb_step_m])
        pts.append(np.stack([p + 0.5 * step, p + step]))
        p = p + step
    if not movers:  # one scene for every step: one distance query for all the points
        return float(primitive_sdf(course.geometry, np.concatenate(pts)).min())
    best = np.inf
    for k, step_pts in enumerate(pts):  # the movers' state after action count + k, as the follower predicts it
        s_m, d = advance_movers(follower.table, s_m, d, count + k, w.cfg.mover_every_n_actions)
        best = min(best, float(primitive_sdf(course.geometry, step_pts, mover_offsets_m(follower.table, s_m)).min()))
    return best


class RouteTeacher:
    """``teacher(student_actions)`` → (labels, weights): each sub-env's route-follower action (gas, rotation,
    elevation) now, (N, 3) float32, and its weight in the imitation loss, (N,) float32.

    ``envs``: a native scannav vector env (its ``task`` is a TaskBatch of N drones on one course, or a
    MultiCourseTask of N single-drone TaskBatches). Followers are built per course on first use and kept
    while that course's task lives (a MultiCourseTask reuses a course's task for the next sub-env that
    draws it, so a follower is rebuilt only for new courses).
    """

    def __init__(self, envs, only_when_unsafe: bool = False, horizon_steps: int = 3,
                 margin_m: float | None = None) -> None:
        """``margin_m`` None: the env's own onboard collision distance (``EnvConfig.detector.threshold_m``)."""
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
        self._multi = hasattr(task, "tasks")
        # Keyed by the sub-task object itself (weakly): a freed task's id may be reused by a new course's.
        self._followers: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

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
        (weights 1 where holding them comes within ``margin_m`` of an obstacle, else 0); otherwise every
        weight is 1.
        """
        if self.only_when_unsafe and student_actions is None:
            raise ValueError("RouteTeacher(only_when_unsafe=True) needs the policy's actions to judge them")
        task = self.envs.task
        pos, yaw = task.world.pos_world_m, task.world.yaw_rad
        out = np.empty((self.num_envs, 3), dtype=np.float32)
        weight = np.ones(self.num_envs, dtype=np.float32)
        for i in range(self.num_envs):
            f = self._follower(task.tasks[i], 0) if self._multi else self._follower(task, i)
            p = pos[i].copy()
            out[i] = f.act_pose(p, float(yaw[i]))
            if self.only_when_unsafe:
                clear = held_action_clearance_m(f, p, float(yaw[i]), student_actions[i], self.horizon_steps)
                weight[i] = float(clear < self.margin_m)
        return out, weight
