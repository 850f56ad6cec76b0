"""Compare methods on experiments: ``comparison.md``, ``comparison.csv`` and ``comparison_rmse.png``.

    python scripts/compare.py --configs configs/exp*.yaml --methods optimal,ilc,twr,sac \\
        [--repeats 10] [--jobs 2] [--out runs/compare] [--set key=value ...] [--timesteps N] [--force]

Each method runs on each experiment (or an existing run directory with the same config is reused)
in a local process pool; the table is read back from the run directories. See
:mod:`baselines.comparison` for the layout, the repeats and the paper's reference values.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# Run as a file (python scripts/compare.py) from a checkout: make the packages importable.
_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from baselines import comparison, registry
from ilc_trainer.cli_common import run_cli


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    p = argparse.ArgumentParser(prog="scripts/compare.py", description=__doc__.splitlines()[0])
    p.add_argument("--configs", nargs="+", required=True, metavar="YAML",
                   help="experiment configs (glob patterns are expanded, e.g. 'configs/exp*.yaml')")
    p.add_argument("--methods", default="optimal,ilc,twr,sac",
                   help=f"comma list of methods among {','.join(registry.METHODS)} (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=1, help="repeats per seed-dependent method (seed + k)")
    p.add_argument("--jobs", type=int, default=2, help="parallel worker processes (default: %(default)s)")
    p.add_argument("--out", type=Path, default=Path("runs/compare"), help="output folder (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key in every run (dotted, value parsed as YAML); repeatable")
    p.add_argument("--timesteps", type=int, default=None, help="training budget of the SB3 methods (env steps)")
    p.add_argument("--force", action="store_true", help="rerun even where a matching run directory exists")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the comparison; exit 0 if every run succeeded, 1 if some failed, 2 on bad input."""
    args = build_parser().parse_args(argv)

    def _main() -> int:
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        configs = comparison.expand_configs(args.configs)
        res = comparison.compare(configs, methods, repeats=args.repeats, out_dir=args.out,
                                 overrides=args.overrides, timesteps=args.timesteps, force=args.force,
                                 jobs=args.jobs, progress=not args.quiet)
        failed = [o for o in res["outcomes"] if o.status == "failed"]
        for o in failed:
            print(f"failed: {o.task.experiment} / {o.task.method} -> {o.task.run_dir}: {o.error}", file=sys.stderr)
        n_reused = sum(o.status == "reused" for o in res["outcomes"])
        print(f"{len(res['outcomes'])} runs ({n_reused} reused, {len(failed)} failed) -> {res['md']}, "
              f"{res['csv']}, {res['png']}")
        return 1 if failed else 0

    return run_cli(_main)


if __name__ == "__main__":
    sys.exit(main())
