"""``report.md``: a run's metrics and figures for people who do not open a viewer."""

from __future__ import annotations

import json
from pathlib import Path

from shaker_env.io import atomic_write_text


def write_report(run_dir: str | Path) -> Path:
    """Write ``report.md`` in ``run_dir`` from its ``metrics.json`` and PNG figures."""
    run_dir = Path(run_dir)
    m = json.loads((run_dir / "metrics.json").read_text())
    lines = [f"# Run `{run_dir.name}` ({m.get('method', '?')})", "", "| metric | value |", "|---|---|"]
    for key in ("rmse_n", "opr_pct", "r", "e", "c", "peak_displacement_m", "peak_voltage_v", "wall_s"):
        if key in m:
            lines.append(f"| {key} | {m[key]:.4g} |")
    lines.append("")
    for png in sorted(run_dir.glob("*.png")):
        lines += [f"![{png.stem}]({png.name})", ""]
    path = run_dir / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path
