"""Benchmark of the paper's exact settings: one real iteration of ``configs/paper.yaml`` on the device it finds.

Measured, not extrapolated: ``python -m ilc_trainer --config configs/paper.yaml --set ilc.max_iterations=1
--set ilc.device=auto`` in a fresh process (Table 2's training to its own stop: goal, max_fail or the
10 000-epoch cap), then its seconds per epoch (the iteration's training wall over its epochs) and per
iteration. The cost of the paper's protocol (16 experiments x 10 repeats) follows from that iteration
and Table 5's mean best iteration (7.34) plus the 7 unimproved ones that end a run: an estimate, and
labelled so (later iterations train on a fuller buffer, so it is a lower bound).

Hours on 2 CPU cores, minutes on a GPU: ``scripts/benchmark.py`` runs it only with ``--only paper``.
Run as ``python scripts/bench/paper.py [--quick]`` (quick: 3 epochs on a 2 s reference, a smoke test).
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts" / "bench"))

from bench_cli import section_main  # noqa: E402
from trainer import _cli_run  # noqa: E402

#: Table 5: the iteration of the best RMSE, mean over the 16 experiments; Table 4: iterations without improvement
PAPER_BEST_ITERATION, PAPER_UNIMPROVED = 7.34, 7
PROTOCOL_RUNS = 16 * 10


def run(quick: bool = False) -> dict[str, Any]:
    """One paper.yaml iteration: ``{"iteration": {...}, "device": ..., "protocol_estimate_h": ..., "targets_met": {}}``."""
    import torch

    overrides = ["ilc.max_iterations=1", "ilc.device=auto"]
    if quick:
        overrides += ["ilc.train.epochs=3", "reference.duration_s=2"]
    with tempfile.TemporaryDirectory(prefix="bench-paper-") as tmp:
        out = Path(tmp) / "paper"
        summary = _cli_run(ROOT / "configs" / "paper.yaml", out, overrides, rerun="off")
        entry = json.loads((out / "metrics.json").read_text())["history"][0]
    epochs = max(int(entry["epochs"]), 1)
    iteration_s = float(entry["iteration_wall_s"])
    per_run = PAPER_BEST_ITERATION + PAPER_UNIMPROVED
    cuda = torch.cuda.is_available()
    return {
        "command": "python -m ilc_trainer --config configs/paper.yaml " + " ".join(f"--set {o}" for o in overrides),
        "device": torch.cuda.get_device_name(0) if cuda else f"cpu ({torch.get_num_threads()} torch threads)",
        "epochs": epochs,
        "epoch_cap": 3 if quick else 10000,  # Table 2's (paper.yaml), stated next to the numbers
        "assessment": entry.get("assessment", "safe"),
        "train_stop": entry["train_stop"],
        "rows": int(entry["buffer_points"]),
        "train_wall_s": round(float(entry["train_wall_s"]), 2),
        "s_per_epoch": round(float(entry["train_wall_s"]) / epochs, 4),
        "s_per_iteration": round(iteration_s, 2),
        "rmse_n": entry["rmse_n"],
        "process_wall_s": summary["process_wall_s"],
        "protocol_estimate_h": round(PROTOCOL_RUNS * per_run * iteration_s / 3600, 1),
        "protocol_estimate_basis": f"{PROTOCOL_RUNS} runs x {per_run:g} iterations (Table 5's mean best iteration "
                                   f"{PAPER_BEST_ITERATION} + {PAPER_UNIMPROVED} unimproved) x this iteration: an "
                                   "estimate (later iterations train on more rows)",
        "targets_met": {},
    }


def main(argv: list[str] | None = None) -> int:
    """Print the benchmark's JSON."""
    return section_main(run, __doc__, "3 epochs on a 2 s reference (smoke test)", argv)


if __name__ == "__main__":
    sys.exit(main())
