"""The SCAN policies shipped with scannav (issue 7), trained from scratch with ``scannav train``.

``<name>.pt`` is a weights-only checkpoint (policy and value networks, their
normalisation, the train and env configs and the step counters; no optimiser
or env state), loadable with :func:`scannav.agent.inference.load_policy`;
``<name>.onnx`` is the same policy exported by ``scannav export``. The value
network is shipped so that ``scannav ros node --learn`` can continue training
on the drone. How each was trained (steps, wall-clock, machine) is in
``reports/logs/<name>/summary.json`` and REPORT.md.
"""

from __future__ import annotations

from pathlib import Path

POLICY_DIR = Path(__file__).parent
"""Folder holding the shipped files."""
NAMES = ("static", "dynamic", "general", "navigator")
"""Shipped policies: one trained on each of the paper's training courses (static, dynamic); the generalist
trained on generated courses (general, issue 14; RGB-D only, as the paper); the goal-conditioned navigator
(navigator, issue 17; RGB-D plus the goal vector). General and navigator are early, still-training snapshots:
their measured rates are in reports/logs/<name>/summary.json and tests/test_shipped_policies.py."""
FORMATS = ("pt", "onnx")


def shipped_policy_path(name: str, fmt: str = "pt", policy_dir: str | Path | None = None) -> Path:
    """Path of shipped policy ``name`` in format ``fmt`` ("pt" or "onnx"); FileNotFoundError if absent."""
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS}, got {fmt!r}")
    p = Path(policy_dir or POLICY_DIR) / f"{name}.{fmt}"
    if not p.is_file():
        known = sorted(q.stem for q in Path(policy_dir or POLICY_DIR).glob(f"*.{fmt}"))
        raise FileNotFoundError(f"no shipped policy {p.name} in {p.parent} (available: {known or 'none'})")
    return p


def available(policy_dir: str | Path | None = None) -> list[str]:
    """Names of the policies present as ``.pt`` files."""
    return sorted(q.stem for q in Path(policy_dir or POLICY_DIR).glob("*.pt"))
