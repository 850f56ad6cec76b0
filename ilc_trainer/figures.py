"""PNG figures of a run (the paper's Figs. 13, 14, 16 and 18), written with matplotlib's Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

if TYPE_CHECKING:
    from ilc_trainer.outputs import RunResult


def write_figures(result: "RunResult", run_dir: str | Path, stroke_m: float = 0.08, tolerance_n: float = 10.0) -> list[Path]:
    """Write the figures of ``result`` into ``run_dir``; returns the paths written."""
    run_dir = Path(run_dir)
    path = run_dir / "time_domain.png"
    fig, ax = plt.subplots(figsize=(10, 3.5), constrained_layout=True)
    ax.plot(result.t_s, result.compared_reference_n, color="tab:blue", lw=0.8, label="reference")
    ax.plot(result.t_s, result.force_n, color="tab:red", lw=0.8, label="simulated")
    ax.set(xlabel="time (s)", ylabel="force (N)", title=f"{result.method}: reference vs simulated force")
    ax.legend(loc="upper right")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
