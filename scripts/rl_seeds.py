"""Resumable seed runner: train a leaderboard row's missing seeds, one process at a time, reusing finished ones.

    nohup nice -n 19 python scripts/rl_seeds.py --row ppo_lowstd --seeds 0-4 > runs/rl_seeds.log 2>&1 &
    python scripts/rl_seeds.py --row ppo_lowstd --seeds 0-4 --dry-run      # what is done, what would run

A seed is finished when any ``results/rl_runs_*.json`` (``--results``) holds a test run of that row and
seed; it is not trained again. Each missing seed runs ``scripts/rl_baselines.py`` with the row's
committed flags (:data:`ROWS`, the same as the leaderboard's commands) as its own process, its results
in ``results/rl_runs_<row>_s<seed>.json`` (written when the seed ends: a seed cut short leaves no file
and simply runs again) and its agent under ``runs/rl_<row>/``. The seeds run one after another, never
in parallel (a shared machine). Afterwards rebuild the leaderboard with the printed ``--from-json``
list and ``scripts/rl_report.py``.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COMMON = ["--threads", "1"]
#: the id a row trains on, where it is not ShakerForceRL-v1
ROW_ENV: dict[str, str] = {"ppo_long_v2": "ShakerForceRL-v2"}
#: each row's rl_baselines.py flags (those of its committed results/rl_runs_*.json commands)
ROWS: dict[str, list[str]] = {
    "ppo": ["--algos", "ppo", "--timesteps", "ppo=327680", "--eval-every", "ppo=20480"],
    "ppo_lowlr": ["--algos", "ppo", "--hyperparams", "ppo=configs/rl/ppo_lowlr.yaml", "--tag", "ppo_lowlr",
                  "--eval-every", "20480"],
    "ppo_lowstd": ["--algos", "ppo", "--hyperparams", "ppo=configs/rl/ppo_lowstd.yaml", "--tag", "ppo_lowstd",
                   "--eval-every", "20480"],
    "ppo_long": ["--algos", "ppo", "--hyperparams", "ppo=configs/rl/ppo_long.yaml", "--tag", "ppo_long",
                 "--eval-every", "40960"],
    # the same trial trained (and selected on validation) on the -v2 references (ROW_ENV)
    "ppo_long_v2": ["--algos", "ppo", "--hyperparams", "ppo=configs/rl/ppo_long.yaml",
                    "--tag", "ppo_long_v2", "--eval-every", "40960"],
    "sac": ["--algos", "sac", "--eval-every", "sac=8000"],
    "sac_tuned": ["--algos", "sac", "--hyperparams", "sac=configs/rl/sac_tuned.yaml", "--tag", "sac_tuned",
                  "--eval-every", "sac=8000"],
    "bc": ["--algos", "bc", "--bc-references", "10", "--bc-epochs", "100"],
}


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` or ``"3,4"`` (or both, ``"0-2,5"``) as a sorted list.

    Raises:
        ValueError: naming ``--seeds``, for anything else or a negative seed.
    """
    seeds: set[int] = set()
    try:
        for item in [t.strip() for t in text.split(",") if t.strip()]:
            lo, sep, hi = item.partition("-")
            seeds.update(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    except ValueError:
        raise ValueError(f"--seeds: expected N, N-M or a comma-separated list of them, got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds: expected seeds >= 0, got {text!r}")
    return sorted(seeds)


def finished(row: str, results: Path) -> dict[int, str]:
    """``{seed: file}``: the seeds of ``row`` with a test run in some ``rl_runs_*.json`` under ``results``."""
    done: dict[int, str] = {}
    for path in sorted(results.glob("rl_runs_*.json")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue  # not ours to judge here; rl_baselines --from-json names an unreadable file
        for run in doc.get("runs", []) if isinstance(doc, dict) else []:
            if run.get("method") == row and isinstance(run.get("seed"), int) and run.get("split") == "test":
                done.setdefault(run["seed"], str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path))
    return done


def command(row: str, seed: int, results: Path) -> list[str]:
    """The rl_baselines.py command line of one seed of ``row``."""
    out = results / f"rl_runs_{row}_s{seed}"
    if out.is_absolute() and out.is_relative_to(ROOT):
        out = out.relative_to(ROOT)  # run from ROOT: the command recorded in the results reads as the docs' ones
    env = ROW_ENV.get(row, "ShakerForceRL-v1")
    return [sys.executable, "scripts/rl_baselines.py", "--env", env, *COMMON, *ROWS[row], "--seeds", str(seed),
            "--out", str(out), "--save-agents", f"runs/rl_{row}"]


def _child_cpu_s() -> float:
    """User + system CPU seconds of the finished child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--row", required=True, help=f"one of {', '.join(ROWS)}")
    parser.add_argument("--seeds", default="0-4")
    parser.add_argument("--results", default=str(ROOT / "results"))
    parser.add_argument("--dry-run", action="store_true", help="print what is finished and what would run")
    args = parser.parse_args(argv)
    if args.row not in ROWS:
        parser.error(f"--row: expected one of {', '.join(ROWS)}, got {args.row!r}")
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        parser.error(str(exc))
    results = Path(args.results)
    done = finished(args.row, results)
    for seed in seeds:
        if seed in done:
            print(f"rl_seeds: {args.row} seed {seed}: finished in {done[seed]}, reused", flush=True)
            continue
        cmd = command(args.row, seed, results)
        print(f"rl_seeds: {args.row} seed {seed}: " + ("would run " if args.dry_run else "running ")
              + " ".join(cmd[1:]), flush=True)
        if args.dry_run:
            continue
        t0, c0 = time.perf_counter(), _child_cpu_s()
        rc = subprocess.call(cmd, cwd=ROOT)
        # CPU time, not wall: on a shared machine the wall says more about the neighbours than the seed
        print(f"rl_seeds: {args.row} seed {seed}: exit {rc} after {time.perf_counter() - t0:.0f} s wall, "
              f"{_child_cpu_s() - c0:.0f} s CPU", flush=True)
        if rc != 0:
            return rc
    files = sorted(set(finished(args.row, results).values()))
    print("rl_seeds: the row's results files (for rl_baselines.py --from-json): " + ",".join(files), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
