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
"""

from __future__ import annotations

import weakref

import numpy as np

from ..eval.scripted import MoverAwareFollower


class RouteTeacher:
    """``teacher()`` → (N, 3) float32: each sub-env's route-follower action (gas, rotation, elevation) now.

    ``envs``: a native scannav vector env (its ``task`` is a TaskBatch of N drones on one course, or a
    MultiCourseTask of N single-drone TaskBatches). Followers are built per course on first use and kept
    while that course's task lives (a MultiCourseTask reuses a course's task for the next sub-env that
    draws it, so a follower is rebuilt only for new courses).
    """

    def __init__(self, envs) -> None:
        task = getattr(envs, "task", None)
        if task is None or not hasattr(task, "world"):
            raise ValueError(f"RouteTeacher needs a native scannav vector env (ScanNavVectorEnv or "
                             f"ProcgenVectorEnv), got {type(envs).__name__}")
        self.envs, self.num_envs = envs, int(envs.num_envs)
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

    def __call__(self) -> np.ndarray:
        task = self.envs.task
        pos, yaw = task.world.pos_world_m, task.world.yaw_rad
        out = np.empty((self.num_envs, 3), dtype=np.float32)
        for i in range(self.num_envs):
            f = self._follower(task.tasks[i], 0) if self._multi else self._follower(task, i)
            out[i] = f.act_pose(pos[i].copy(), float(yaw[i]))
        return out
