"""Benchmark of the baselines: the constrained optimum's solve time and certificate, TWR's time and RMSE ratio.

Target (issue): a 20 s reference at 1 kHz (~21 000 samples with padding) solved to optimality, QP
assembly and certificate included, in under 2 s. Run as ``python scripts/bench/optimal.py [--quick]``
or call :func:`run` (``scripts/benchmark.py`` does).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from baselines.optimal import solve_optimal
from baselines.twr import twr_solve
from shaker_env.model import ShakerModel

#: the issue's target for the optimum on a 20 s reference at 1 kHz, s
TARGET_S = 2.0


def _reference(duration_s: float, seed: int = 0) -> tuple[np.ndarray, str]:
    """The benchmark reference: a synthetic static-random force (low amplitude, ~30 N RMS) at 1 kHz."""
    from shaker_env.references import synthetic

    ref = synthetic("static_random", seed=seed, fs_hz=1000.0, pad_samples=500, duration_s=duration_s)
    return ref.force_n, f"synthetic('static_random', seed={seed}, amplitude='low')"


def run(quick: bool = False) -> dict[str, Any]:
    """Time the optimum (build + solve + certificate + re-simulation) and TWR on one reference.

    Args:
        quick: a 5 s reference and a single timing (smoke test); else 20 s, best of 3.

    Returns:
        ``{"targets_met": {...}, "reference": ..., "optimal": {...}, "twr": {...}}`` with times in s,
        RMSE in N (the 2 s target is only judged on the full 20 s run).
    """
    duration_s = 5.0 if quick else 20.0
    ref, kind = _reference(duration_s)
    model = ShakerModel()

    # Wall time is what the target is about; CPU time shows how much of it a busy machine took.
    times, cpu, sols = [], [], []
    for _ in range(1 if quick else 3):
        t0, c0 = time.perf_counter(), time.process_time()
        sols.append(solve_optimal(model, ref))
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    sol = sols[int(np.argmin(times))]  # the fastest run's breakdown goes with the reported time
    cert = sol.certificate

    t0 = time.perf_counter()
    twr = twr_solve(model, ref, iterations=30)
    twr_s = time.perf_counter() - t0

    within_limits = bool(np.max(np.abs(sol.drive_v)) <= model.params.v_limit_v
                         and np.max(np.abs(sol.displacement_m)) <= model.params.stroke_m)
    targets_met = {
        "optimal: primal and dual objectives agree (relative gap < 1e-6)": bool(cert["duality_gap_rel"] < 1e-6),
        "optimal: drive within +-v_limit and the stroke": within_limits,
        "twr: never better than the optimum": bool(twr.rmse_n >= cert["rmse_n"]),
    }
    if not quick:
        targets_met[f"optimal: 20 s reference at 1 kHz in < {TARGET_S:g} s"] = bool(min(times) < TARGET_S)
    return {
        "targets_met": targets_met,
        "reference": {"kind": kind, "duration_s": duration_s, "n_samples": int(ref.size),
                      "rms_n": float(np.sqrt(np.mean(ref**2)))},
        "optimal": {
            "total_s": float(min(times)),
            "all_s": [float(t) for t in times],
            "cpu_s": [float(t) for t in cpu],
            "build_s": float(sol.build_s),
            "solve_s": float(sol.solve_s),
            "target_s": TARGET_S if not quick else None,
            "meets_target": bool(min(times) < TARGET_S) if not quick else None,
            "status": cert["status"],
            "iterations": cert["iterations"],
            "duality_gap_rel": cert["duality_gap_rel"],
            "primal_objective_n2": cert["primal_objective_n2"],
            "dual_objective_n2": cert["dual_objective_n2"],
            "primal_residual": cert["primal_residual"],
            "dual_residual": cert["dual_residual"],
            "rmse_n": cert["rmse_n"],
            "peak_voltage_v": float(np.max(np.abs(sol.drive_v))),
            "peak_displacement_m": float(np.max(np.abs(sol.displacement_m))),
        },
        "twr": {
            "wall_s": float(twr_s),
            "iterations": len(twr.history) - 1,
            "best_iteration": twr.best_iteration,
            "rmse_n": twr.rmse_n,
            "rmse_ratio_to_optimal": twr.rmse_n / cert["rmse_n"] if cert["rmse_n"] > 0 else float("inf"),
        },
    }


def main(argv: list[str] | None = None) -> int:
    """Print the benchmark as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="5 s reference, one timing")
    args = parser.parse_args(argv)
    result = run(quick=args.quick)
    json.dump(result, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
