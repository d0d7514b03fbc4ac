"""Warm start: a fresh run's networks initialised from another run's checkpoint (``--init-from``).

Beyond the paper, which trains every policy from scratch (§3). The navigator
(issue 17) sees what the generalist sees plus a goal vector, so the generalist's
conv trunks, which already tell free space from obstacles, are a better start
than random weights. The reverse also holds: a goal-blind generalist (issue 14)
can start from a navigator's trunks, which have flown far more clutter. Only
the weights travel: the optimiser, the step counters, the RNGs and the env
state start fresh, so the new run is a new run.

Rules, per tensor of the new model:

* the same name and shape in the source: copied;
* the ``fc`` layer of a trunk that gained goal inputs (new shape ``(H, F + 4)``,
  source ``(H, F)``): the image columns ``[:, :F]`` are copied and the goal
  columns keep their fresh initialisation, so the goal starts as a small
  perturbation of the source policy rather than being ignored;
* the ``fc`` layer of a goal-blind trunk from a goal-conditioned source (new
  shape ``(H, F)``, source ``(H, F + 4)``: a generalist from a navigator's
  trunks): the image columns are copied and the goal columns are folded into
  the bias as the source's response to :data:`BLIND_GOAL`, a target straight
  ahead at the distance clip. The new policy starts as the navigator told
  "fly on forward", which is what the paper's goal-blind SCAN does along its
  course (§3); its ``fc.bias`` is reported as ``folded``;
* the first convolution of a frame-stacking trunk (``EnvConfig.frame_stack``
  = k > 1, new shape ``(C, 4k, ...)`` for RGB-D) from a single-frame source
  (``(C, 4, ...)``): the source's weights go to the current frame's channels
  (rgb 0:3, depth 3k; the env's channel layout, newest frame first) and the
  older frames' weights are zero, so the new policy starts acting exactly as
  the source (it cannot yet see motion, and learns to); reported as ``stacked``.
  A ``NetworkConfig.frame_delta`` trunk reads its older frames as differences
  from the newest, and zero weights on them act the same way;
* the first convolution of a k-frame trunk from a k-frame source of another
  frame encoding (raw frames into ``frame_delta``, back, or another
  ``frame_delta_gain``): converted exactly
  (:func:`~scannav.agent.networks.delta_to_raw_conv1`, then
  :func:`~scannav.agent.networks.raw_to_delta_conv1`), so the new policy acts
  as the source; reported as ``swapped``. The ``pre.frame_delta_gain`` buffer a
  delta network holds is the target's own (kept), and a source's is dropped;
* only in the new model (the goal's ``goal_scale`` buffer, the auxiliary ``mover_head``): kept as initialised;
  only in the source (its ``mover_head``, into a run without one): dropped;
  only in a goal-conditioned source that is narrowed (its ``goal_scale``): dropped;
* anything else (a different trunk, other image keys): ``ValueError`` naming
  the tensor, before anything is changed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from .. import runs
from ..env.frame_stack import FRAME_CHANNELS, SINGLE_FRAME_KEYS
from ..env.goal import GOAL_DIM
from .networks import delta_to_raw_conv1, raw_to_delta_conv1

DELTA_GAIN = "frame_delta_gain"
"""The buffer a ``NetworkConfig.frame_delta`` network's preprocessor holds (``pre.frame_delta_gain``: its gain)."""

BLIND_GOAL = (1.0, 0.0, 0.0, 1.0)
"""The normalised goal input (body-frame unit vector x, y, z, distance / clip) folded into a goal-blind
trunk's ``fc.bias`` when it is narrowed from a goal-conditioned source: straight ahead, as far as the clip."""


def warm_start_state(target: dict[str, torch.Tensor], source: dict[str, torch.Tensor], where: str = "source",
                     layout: tuple[tuple[str, ...], int] | None = None
                     ) -> tuple[dict[str, torch.Tensor], dict[str, list[str]]]:
    """The target state with the source's weights copied in by the rules above.

    Returns ``(new_state, report)`` with report keys ``copied``, ``widened``
    (fc layers whose image columns were copied), ``narrowed`` (fc layers whose goal columns were dropped),
    ``folded`` (their biases, which took in :data:`BLIND_GOAL`'s response), ``stacked`` (first convolutions
    of a frame stack from a single-frame source), ``swapped`` (first convolutions converted between raw frames
    and frame differences), ``kept`` (target-only) and ``dropped`` (source-only goal buffers, frame-delta
    gains and mover heads).

    ``layout``: the target's (image keys, frames per key), needed only to convert a first convolution between
    the two frame encodings (ValueError if it is needed and not given).
    """
    out, report = {}, {"copied": [], "widened": [], "narrowed": [], "folded": [], "stacked": [], "swapped": [],
                       "kept": [], "dropped": []}
    narrowed = _narrowed_layers(target, source)
    for name, t in target.items():
        s = source.get(name)
        if name.endswith(DELTA_GAIN):  # the target's configured gain; its conv1 is converted to it below
            out[name] = t.clone()
            report["kept"].append(name)
        elif s is None:
            if not name.endswith("goal_scale") and not _is_mover_head(name):
                raise ValueError(f"--init-from {where}: it has no tensor {name!r} (shape {tuple(t.shape)}); "
                                 f"its networks differ from this run's")
            out[name] = t.clone()
            report["kept"].append(name)
        elif name in narrowed:
            out[name] = s[:, :t.shape[1]].detach().to(t.dtype).clone()
            report["narrowed"].append(name)
        elif name.endswith("fc.bias") and name[:-len("bias")] + "weight" in narrowed and s.shape == t.shape:
            w_goal = source[name[:-len("bias")] + "weight"][:, -GOAL_DIM:].detach().to(torch.float64)
            fold = w_goal @ torch.tensor(BLIND_GOAL, dtype=torch.float64)
            out[name] = (s.detach().to(torch.float64) + fold).to(t.dtype)
            report["folded"].append(name)
        elif name.endswith("trunk.conv1.weight") and s.shape == t.shape and \
                _delta_gain(name, target) != _delta_gain(name, source):
            if layout is None or layout[1] < 2:
                raise ValueError(f"--init-from {where}: {name!r} reads its frames {_encoding(name, source)} there "
                                 f"and {_encoding(name, target)} here; converting it needs the target's frame layout")
            keys, k = tuple(layout[0]), int(layout[1])
            w, g_s, g_t = s.detach().to(t.dtype), _delta_gain(name, source), _delta_gain(name, target)
            w = w if g_s is None else delta_to_raw_conv1(w, keys, k, g_s)
            out[name] = w if g_t is None else raw_to_delta_conv1(w, keys, k, g_t)
            report["swapped"].append(name)
        elif s.shape == t.shape:
            out[name] = s.detach().to(t.dtype).clone()
            report["copied"].append(name)
        elif name.endswith("trunk.conv1.weight") and _stack_layout(s, t) is not None:
            out[name] = _stacked_conv1(s.detach().to(t.dtype), t, *_stack_layout(s, t))
            report["stacked"].append(name)
        elif (name.endswith("fc.weight") and s.dim() == 2 and t.dim() == 2 and s.shape[0] == t.shape[0]
              and s.shape[1] < t.shape[1]):
            w = t.clone()
            w[:, :s.shape[1]] = s.to(t.dtype)
            out[name] = w
            report["widened"].append(name)
        else:
            raise ValueError(f"--init-from {where}: tensor {name!r} has shape {tuple(s.shape)} there and "
                             f"{tuple(t.shape)} here; its networks differ from this run's")
    unused = sorted(set(source) - set(target))
    # A delta source into raw frames; a source's auxiliary mover head into a run without one.
    report["dropped"] += [n for n in unused if n.endswith(DELTA_GAIN) or _is_mover_head(n)]
    unused = [n for n in unused if not (n.endswith(DELTA_GAIN) or _is_mover_head(n))]
    if narrowed:  # a goal-conditioned source narrowed to a goal-blind run: its goal buffers have no use here
        report["dropped"] += [n for n in unused if n.endswith("goal_scale")]
        unused = [n for n in unused if n not in report["dropped"]]
    if unused:
        raise ValueError(f"--init-from {where}: tensors {unused[:4]} have no place in this run's networks")
    return out, report


def _is_mover_head(name: str) -> bool:
    """The auxiliary mover head's tensors (``NetworkConfig.mover_head``): kept fresh in a target, dropped from a
    source."""
    return name.startswith("policy.mover_head.")


def _delta_gain(conv1_name: str, state: dict[str, torch.Tensor]) -> float | None:
    """The frame-difference gain of the network of ``conv1_name`` in ``state`` (None: it reads raw frames)."""
    g = state.get(f"{conv1_name[:-len('trunk.conv1.weight')]}pre.{DELTA_GAIN}")
    return None if g is None else float(g)


def _encoding(conv1_name: str, state: dict[str, torch.Tensor]) -> str:
    g = _delta_gain(conv1_name, state)
    return "raw" if g is None else f"as differences (gain {g:g})"


def _stack_layout(source: torch.Tensor, target: torch.Tensor) -> tuple[tuple[str, ...], int] | None:
    """(image keys, frames k) when ``target`` is the first convolution of a k-frame trunk and ``source`` that of a
    single-frame trunk with the same keys, kernel and output channels; else None."""
    if source.dim() != 4 or target.dim() != 4 or source.shape[0] != target.shape[0] or \
            source.shape[2:] != target.shape[2:]:
        return None
    keys = SINGLE_FRAME_KEYS.get(int(source.shape[1]))
    if keys is None or target.shape[1] % source.shape[1] or target.shape[1] // source.shape[1] < 2:
        return None
    return keys, int(target.shape[1] // source.shape[1])


def _stacked_conv1(source: torch.Tensor, target: torch.Tensor, keys: tuple[str, ...], k: int) -> torch.Tensor:
    """conv1 weights (C, Cin k, kh, kw) that act on a k-frame stack as ``source`` (C, Cin, kh, kw) acts on its
    newest frame: the source's input channels at the current frame's channels, zeros for the older frames.
    Layout per key, in the env's order (rgb, then depth): k frames of its per-frame channels, newest first."""
    w = torch.zeros_like(target)
    src_at, dst_at = 0, 0
    for key in keys:
        per = FRAME_CHANNELS[key]
        w[:, dst_at:dst_at + per] = source[:, src_at:src_at + per]  # frame 0 = the current frame
        src_at, dst_at = src_at + per, dst_at + per * k
    return w


def _narrowed_layers(target: dict[str, torch.Tensor], source: dict[str, torch.Tensor]) -> set[str]:
    """The fc weights that lose exactly the goal's columns: a goal-blind target trunk (no ``goal_scale``
    beside it) from a goal-conditioned source trunk (one beside it)."""
    out = set()
    for name, t in target.items():
        s = source.get(name)
        if not name.endswith("trunk.fc.weight") or s is None or s.dim() != 2 or t.dim() != 2:
            continue
        net = name[:-len("trunk.fc.weight")]
        if (s.shape[0] == t.shape[0] and s.shape[1] == t.shape[1] + GOAL_DIM and f"{net}pre.goal_scale" in source
                and f"{net}pre.goal_scale" not in target):
            out.add(name)
    return out


def warm_start(trainer: Any, checkpoint: str | Path) -> dict[str, Any]:
    """Load ``checkpoint``'s networks into a fresh ``trainer``'s model (and its learner copy).

    Returns a provenance record for the run config: the source path, its step and the report.
    """
    path = Path(checkpoint)
    data = runs.load_checkpoint(path)
    if "model" not in data:
        raise ValueError(f"--init-from {path}: not a scannav checkpoint (no 'model')")
    pre = trainer.model.policy.pre
    state, report = warm_start_state(trainer.model.state_dict(), data["model"], str(path),
                                     layout=(pre.keys, pre.frame_stack))
    trainer.model.load_state_dict(state)
    if trainer.learner is not trainer.model:
        trainer.learner.load_state_dict(state)
    step = int(data.get("counters", {}).get("global_step", 0))
    return {"path": str(path), "global_step": step,
            "copied": len(report["copied"]), "widened": report["widened"], "kept": report["kept"],
            "narrowed": report["narrowed"], "folded": report["folded"], "stacked": report["stacked"],
            "swapped": report["swapped"], "dropped": report["dropped"]}
