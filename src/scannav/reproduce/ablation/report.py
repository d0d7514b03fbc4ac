"""What ``scannav ablate`` writes next to the run folders: ``ablation.png``, ``ablation.md`` and ``summary.json``."""

from __future__ import annotations

import json
from pathlib import Path

from .figure import plot_ablation
from .table import ablation_markdown, ablation_summary


def write_report(out_dir: str | Path) -> list[Path]:
    """ablation.png, ablation.md and summary.json in ``out_dir`` from the runs there."""
    out = Path(out_dir)
    summary = ablation_summary(out)
    png = plot_ablation(out, out / "ablation.png")
    md = out / "ablation.md"
    md.write_text(ablation_markdown(summary))
    js = out / "summary.json"
    js.write_text(json.dumps(summary, indent=2) + "\n")
    return [png, md, js]
