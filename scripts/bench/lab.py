"""Benchmark of the lab loop: one ``lab next`` correction step on a 20 s reference, and the loop on a few plants.

Targets (issue 9): one correction step (alignment, checks and the QP step; not the optional refit or
the figures) <= 2 s for a 20 s reference (``next_s``: the whole step, refit and the model's optimum
included, is reported beside it); with every parameter up to +-10 % off, <= 1.10 x the plant's
own optimum within 4 plays, no play beyond the stroke. The loop runs through the files exactly as on
hardware (``ilc_trainer.lab.simulate``). The full sweep is ``scripts/robustness.py``.

Run as ``python scripts/bench/lab.py [--quick]`` or through ``scripts/benchmark.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

_ROOT = Path(__file__).resolve().parents[2]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

#: the issue's target for one correction step on a 20 s reference, s
STEP_TARGET_S = 2.0
#: the issue's target ratio to the plant's optimum within 4 plays at +-10 %
RATIO_TARGET = 1.10


def run(quick: bool = False) -> dict[str, Any]:
    """The optimum's drive of exp11 (walking, 20 s; 5 s with ``quick``), then the loop on +-10 % plants."""
    from baselines import optimal
    from ilc_trainer import lab
    from ilc_trainer.config import load_config
    from ilc_trainer.outputs import write_run

    overrides = ["output.rerun=off", "output.figures=false"] + (["reference.duration_s=5"] if quick else [])
    seeds = (0,) if quick else (0, 1, 2)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "run"
        cfg = load_config(_ROOT / "configs" / "exp11.yaml", overrides, {"output.dir": str(base)})
        t0 = time.perf_counter()
        result = optimal.run(cfg)
        method_s = time.perf_counter() - t0
        write_run(result, cfg, base, figures=False)
        n_samples = int(result.drive_v.size)
        for seed in seeds:
            work = Path(tmp) / f"plant{seed}"
            work.mkdir()
            for name in ("config.yaml", "metrics.json", "drive.csv", "force.csv"):
                (work / name).write_bytes((base / name).read_bytes())
            plant = load_config(work / "config.yaml").build_plant({"mismatch_pct": 10, "seed": seed,
                                                                   "noise_force_n": 1.0})
            plays = lab.simulate(work, plant, 4, progress=False)
            rows.append({"plant_seed": seed, "ratios": [p["ratio"] for p in plays],
                         "step_s": [p["step_s"] for p in plays], "next_s": [p["next_s"] for p in plays],
                         "levels": [p["level"] for p in plays],
                         "stroke_exceeded": any(p["stroke_exceeded"] for p in plays),
                         "plant_optimum_rmse_n": plays[0]["plant_optimum_rmse_n"]})
    steps = [s for r in rows for s in r["step_s"]]
    nexts = [s for r in rows for s in r["next_s"]]
    after4 = [r["ratios"][-1] for r in rows]
    targets = {"lab: no play beyond the stroke": not any(r["stroke_exceeded"] for r in rows)}
    if not quick:
        targets[f"lab: one correction step on a 20 s reference <= {STEP_TARGET_S:g} s (median)"] = \
            bool(np.median(steps) <= STEP_TARGET_S)
        targets[f"lab: +-10 % plants within {RATIO_TARGET:g} x their optimum after 4 plays"] = \
            bool(max(after4) <= RATIO_TARGET)
    return {"targets_met": targets, "n_samples": n_samples, "method": "optimal (robust, exp11)",
            "method_s": method_s, "step_s_median": float(np.median(steps)), "step_s_max": float(np.max(steps)),
            # the whole lab next but its writing: the refit and the current model's optimum (cached) too
            "next_s_median": float(np.median(nexts)), "next_s_max": float(np.max(nexts)),
            "ratio_after_4_max": float(max(after4)), "ratio_after_4_mean": float(np.mean(after4)), "plants": rows}


def main(argv: list[str] | None = None) -> int:
    """Print the benchmark as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="5 s reference, one plant")
    args = parser.parse_args(argv)
    json.dump(run(quick=args.quick), sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
