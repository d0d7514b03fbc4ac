"""Privileged auxiliary labels: which way the moving wall or net in view moves, in the body frame.

Beyond the paper. Moving walls and nets end most of the navigator's failures on generated courses
(REPORT.md), and one RGB-D frame cannot show which way they move (§4.1, §6: they move at constant
speed, back and forth). A frame stack can (``EnvConfig.frame_stack``), but PPO's only signal that the
direction mattered is the -1 of a collision, and in 250k steps the older frame's filters barely grew
(reports/notes.md). An auxiliary task gives that signal directly, as UNREAL's auxiliary tasks (Jaderberg
et al. 2017) and the depth-prediction losses of navigation agents (Mirowski et al. 2017) do: a linear head
on the policy trunk's hidden units (``NetworkConfig.mover_head``) predicts the direction of motion of the
mover in view, and ``PPOConfig.mover_aux_coef`` weighs its squared error in the PPO loss. The label is
privileged simulator state, used only in training; the policy still acts on RGB-D (and a navigator's goal
vector) alone, and the head is not exported.

The label of a state is the unit vector ``R_world_body^T (axis_j dir_j)`` (body frame FLU: x forward,
y left, z up) of the mover j that covers the most pixels of the drone's current camera frame (a privileged
render of primitive ids), with weight 1 where it covers at least :data:`MIN_PIXELS` pixels and its surface
lies within ``range_m`` of the drone centre (the signed distance to its primitives at their current offsets,
:func:`scannav.world.distance.primitive_sdf`), and the zero vector with weight 0 elsewhere (no mover in view
or near, or none in the course). The first version labelled the mover nearest the drone in any direction:
past a wall that is the wall behind, which no frame shows (reports/notes.md, "Frame differences and an
auxiliary mover task", has what each version measured). ``dir_j`` is the direction of the mover's next
travel, which is the direction it moved during the last action except at a turnaround at the end of its
travel.
"""

from __future__ import annotations

import numpy as np

MOVER_LABEL_DIM = 3
"""Entries of a label: the body-frame unit direction of motion (x forward, y left, z up)."""


MIN_PIXELS = 16
"""Least pixels of the 64 x 64 frame a mover must cover for its state to be labelled."""


def visible_mover_direction(world, index: int, prim_id: np.ndarray, range_m: float) -> tuple[np.ndarray, float]:
    """(label (3,) float32, weight 0 or 1) of drone ``index`` of a :class:`~scannav.world.world.WorldBatch`,
    whose camera frame shows primitive ids ``prim_id`` (H, W) (-1: nothing hit)."""
    # Imported here: the networks read MOVER_LABEL_DIM, and they must import without the world's numba kernels.
    from ..world.distance import primitive_sdf
    from ..world.motion import mover_offsets_m

    table = world.movers
    none = np.zeros(MOVER_LABEL_DIM, np.float32), 0.0
    if table.m == 0:
        return none
    geometry = world.course.geometry
    ids = np.asarray(prim_id).reshape(-1)
    seen = geometry.mover[ids[ids >= 0]]
    seen = seen[seen >= 0]
    counts = np.bincount(seen, minlength=table.m)
    j = int(np.argmax(counts))
    if counts[j] < MIN_PIXELS:
        return none
    prims = np.flatnonzero(geometry.mover == j)
    pos = np.asarray(world.pos_world_m[index], dtype=np.float64)
    d = primitive_sdf(geometry, pos[None], mover_offsets_m(table, world.mover_s_m[index]), prims)[0]
    if not float(d.min()) <= range_m:
        return none
    v_world = table.axis[j] * float(world.mover_dir[index, j])
    return (world.rot_world_body[index].T @ v_world).astype(np.float32), 1.0


class MoverLabeler:
    """``labeler()`` -> (labels (N, 3) float32, weights (N,) float32) for the current observations of a native
    scannav vector env (a single-course :class:`~scannav.env.vector_env.ScanNavVectorEnv`, or a
    :class:`~scannav.env.procgen_env.ProcgenVectorEnv` whose sub-envs each fly their own course).

    Read after every step, before the next: the labels belong to the observations that step returned, as
    :class:`~scannav.agent.teacher.RouteTeacher`'s do. Each sub-env with movers costs one extra camera render
    (of primitive ids) per step.
    """

    def __init__(self, envs, range_m: float) -> None:
        task = getattr(envs, "task", None)
        if task is None or not hasattr(task, "world"):
            raise ValueError(f"MoverLabeler needs a native scannav vector env (ScanNavVectorEnv or "
                             f"ProcgenVectorEnv), got {type(envs).__name__}")
        if not (np.isfinite(range_m) and range_m > 0):
            raise ValueError(f"MoverLabeler: range_m must be a finite distance > 0, got {range_m}")
        self.envs, self.num_envs, self.range_m = envs, int(envs.num_envs), float(range_m)
        self._multi = hasattr(task, "tasks")
        self.counts = {"labels": 0, "labelled": 0}
        """States seen, and those labelled (a mover in view within range: weight 1), since :meth:`take_counts`
        last ran."""

    def __call__(self) -> tuple[np.ndarray, np.ndarray]:
        task = self.envs.task
        out = np.zeros((self.num_envs, MOVER_LABEL_DIM), np.float32)
        weight = np.zeros(self.num_envs, np.float32)
        if self._multi:  # one course per sub-env: each sub-task renders its own drone
            for i in range(self.num_envs):
                sub = task.tasks[i]
                if sub.world.movers.m == 0:
                    continue
                w = sub.world
                ids = sub.camera.render_one(w.pos_world_m[0], w.rot_world_body[0], w.mover_offsets_m()[0],
                                            with_ids=True).prim_id[0]
                out[i], weight[i] = visible_mover_direction(w, 0, ids, self.range_m)
        elif task.world.movers.m:
            w = task.world
            ids = task.camera.render(w.pos_world_m, w.rot_world_body, w.mover_offsets_m(), with_ids=True).prim_id
            for i in range(self.num_envs):
                out[i], weight[i] = visible_mover_direction(w, i, ids[i], self.range_m)
        self.counts["labels"] += self.num_envs
        self.counts["labelled"] += int(weight.sum())
        return out, weight

    def take_counts(self) -> dict[str, int]:
        """:attr:`counts` so far, and zero them (the trainer logs the labelled share once per update)."""
        c, self.counts = self.counts, {k: 0 for k in self.counts}
        return c
