"""Benchmark system identification: a simulated 10-minute test, its CSV round trip and the fit.

    .venv/bin/python scripts/bench/identify.py [--quick] [--json out.json]

or call :func:`run` (``scripts/benchmark.py`` does). Target (issue): the 10-minute simulation and
fit take a few seconds at most. Prints wall times (s) and the parameter errors against the
simulated truth (the paper's values). Speed targets are measured here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from shaker_env.identify import PARAM_NAMES, identify, read_test, simulate_test, write_test
from shaker_env.params import ShakerParams


def run(quick: bool = False, noise: float = 0.02, seed: int = 0) -> dict[str, float]:
    """Time simulate -> write CSV -> read CSV -> identify; return timings and relative errors.

    Args:
        quick: a 2-minute test with a 20 000-sample window (smoke test); else the paper's 10 minutes.
        noise: relative RMS sensor noise on the acceleration.
        seed: seed of the simulated test.
    """
    truth = ShakerParams()
    duration_s = 120.0 if quick else 600.0
    out: dict[str, float] = {"duration_s": duration_s}
    t0 = time.perf_counter()
    test = simulate_test(truth, duration_s=duration_s, noise=noise, seed=seed)
    out["simulate_s"] = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "test.csv"
        t0 = time.perf_counter()
        write_test(path, test)
        out["write_csv_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        record = read_test(path)
        out["read_csv_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = identify(record, segment_samples=20000 if quick else None)
    out["identify_s"] = time.perf_counter() - t0
    for k in PARAM_NAMES:
        out[f"rel_error_{k}"] = getattr(res.params, k) / getattr(truth, k) - 1.0
        out[f"rel_std_{k}"] = res.fit.relative_errors()[k]
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print (or write) the result as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2-minute test instead of 10")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    result = run(quick=args.quick)
    text = json.dumps(result, indent=2)
    if args.json is not None:
        from shaker_env.io import atomic_write_text

        atomic_write_text(args.json, text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
