"""The paper's loop's first network against its size (issue 30): iteration 1 alone, at Table 2's criteria.

    python scripts/paper_first_network.py [--configs exp13] [--rungs paper,size_300_128,size_750_250,size_1500_500] \\
        [--seeds 5] [--run-seeds A:B] [--out results/paper_first_network.json] [--runs runs/paper_first_network]
    python scripts/paper_first_network.py --table     # the docs section (docs/ilc.md) from --out; runs nothing
    python scripts/paper_first_network.py --figure results/paper_first_network.png   # runs nothing

Why: read as Fig. 16 draws it (a straight descent from iteration 1 to the best), the paper's Tables 5 and 7
put its first network far above its best (Exp 13: 15.07 N at iteration 11.5 after -10.99 N/it, so about
130 N at iteration 1, against a reference of about 28 N RMS), while ours starts within a few per cent of its
best. A loop that starts near its best has little left to improve. This script measures the first network
alone at each size of the ladder, with the paper's semantics (``scripts/paper_protocol_stats.py``'s
overrides, Matlab's training options, the epoch cap, one torch thread) and ``ilc.max_iterations=1``: its
RMSE, its training and validation MSE (does it memorise its rows?), its epochs and CPU seconds. Seed ``k``
is the statistics script's repeat ``k`` (``seed = <config seed> + k``), so at the config's size iteration 1
is that repeat's first iteration. The paper's own 1500-500-1 (``size_1500_500``) needs no GPU for one
iteration: only the loop's growing buffer makes it expensive.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

import numpy as np  # noqa: E402

from shaker_env.io import atomic_write_json  # noqa: E402
from shaker_run.cli_common import run_cli  # noqa: E402
from shaker_run.config import load_config  # noqa: E402
from shaker_sweep import comparison  # noqa: E402


def _stats_module() -> Any:
    """``scripts/paper_protocol_stats.py`` (the overrides, the paper's rows, the machine record)."""
    spec = importlib.util.spec_from_file_location("paper_protocol_stats_for_first", _ROOT / "scripts" /
                                                  "paper_protocol_stats.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


pps = _stats_module()
GENERATOR = "scripts/paper_first_network.py"
#: the ladder's sizes, smallest first: rung -> (label, size overrides), the statistics script's rungs (the
#: buffer does not matter to iteration 1, so rung (b) is (a) here)
RUNGS: dict[str, tuple[str, list[str]]] = {
    "paper": ("(a) the config's size", []),
    "size_300_128": ("(c) 300 inputs, 128 hidden", pps.VARIANTS["size_300_128"]),
    "size_750_250": ("(c) 750 inputs, 250 hidden", pps.VARIANTS["size_750_250"]),
    "size_1500_500": ("(d) the paper's 1500-500-1, k = 50 000", pps.VARIANTS["size_1500_500"]),
}
DEFINITIONS = {
    "rmse_n": "RMSE of iteration 1's drive as assessed (clipped), N",
    "first_over_protocol_best": "iteration-1 RMSE over the mean best RMSE of the statistics script's `paper` runs "
                                "on that config (its loop at the config's size), per seed; geometric mean",
    "train_loss / val_loss": "iteration 1's training and validation MSE, V² (the target's own units, as Table 2's "
                             "goal), at the weights training returned (Matlab's rule: the best validation epoch's)",
    "val_over_train": "geometric mean over seeds of val_loss / train_loss",
    "paper.first_rmse_n": pps.DEFINITIONS["first_rmse_n"],
}


def rung_overrides(rung: str, epochs: int, extra: list[str]) -> list[str]:
    """Every override of one rung's first iteration: the paper's semantics (as the statistics script's
    ``paper`` variant), the rung's size, one iteration, ``extra``."""
    return [*pps.variant_overrides("paper", epochs), *RUNGS[rung][1], "ilc.max_iterations=1", *extra]


def seed_record(task: comparison.Task) -> dict[str, Any]:
    """One seed's first iteration from its finished run directory."""
    from shaker_run.outputs import read_run

    metrics = read_run(task.run_dir)["metrics"]
    h = metrics["history"][0]
    rec = {"seed_index": task.repeat, "seed": comparison.task_config(task).seed, "run_dir": Path(task.run_dir).name,
           "reference_rms_n": metrics.get("reference_rms_n")}
    rec.update({k: h.get(k) for k in ("rmse_n", "opr_pct", "epochs", "train_stop", "train_loss", "val_loss",
                                      "test_loss", "train_wall_s", "buffer_points")})
    rec["cpu_s"] = pps._read_cpu_record(task.run_dir).get("cpu_s")
    return rec


def run_rung(config_path: str, rung: str, seeds: int, epochs: int, runs_dir: Path, extra: list[str],
             run_seeds: range | None, progress: bool) -> dict[str, Any]:
    """The first iterations of one (config, rung): run the seeds in ``run_seeds`` (all by default), read
    the others where finished."""
    tasks = comparison.plan([config_path], ["ilc"], repeats=seeds, out_dir=runs_dir / rung,
                            overrides=rung_overrides(rung, epochs, extra))
    records, missing = [], []
    for t in tasks:
        if (run_seeds is None or t.repeat in run_seeds) and comparison.finished(t) is None:
            outcome = pps.run_timed(t, progress)
            if outcome.status == "failed":
                records.append({"seed_index": t.repeat, "status": "failed", "error": outcome.error})
                continue
        if comparison.finished(t) is None:
            missing.append(t.repeat)
            continue
        records.append(seed_record(t))
    size = pps.entry_size(tasks[0])
    size["weights"] = pps._weights(size)
    return {"config": config_path, "rung": rung, "label": RUNGS[rung][0], "size": size, "epoch_cap": epochs,
            "overrides": RUNGS[rung][1], "n_seeds": sum("rmse_n" in r for r in records), "missing_seeds": missing,
            "machine": pps._runs_machine([{"machine": pps._read_cpu_record(t.run_dir).get("machine")}
                                          for t in tasks]), "seeds": records}


def summarise(entry: dict[str, Any], protocol: dict[str, Any] | None) -> dict[str, Any]:
    """Mean +- SD of the first network's RMSE and losses, and its ratio to the protocol loop's best."""
    ok = [r for r in entry["seeds"] if "rmse_n" in r]
    out: dict[str, Any] = {k: pps.mean_std([r.get(k) for r in ok])
                           for k in ("rmse_n", "opr_pct", "train_loss", "val_loss", "epochs", "cpu_s")}
    ratios = [r["val_loss"] / r["train_loss"] for r in ok if r.get("train_loss") and r.get("val_loss") is not None]
    out["val_over_train"] = float(np.exp(np.mean(np.log(ratios)))) if ratios else None
    best = (protocol or {}).get("best_rmse_n", {}).get("mean")
    out["protocol_best_rmse_n"] = best
    out["first_over_protocol_best"] = (float(np.exp(np.mean(np.log([r["rmse_n"] / best for r in ok]))))
                                       if ok and best else None)
    return out


def markdown_table(doc: dict[str, Any]) -> str:
    """docs/ilc.md's first-network section from the JSON."""
    lines = ["| config | rung | inputs – hidden (weights) | seeds | iteration-1 RMSE (N) | over the loop's best at (a) "
             "| iteration-1 OPR (%) | train / val MSE (V²) | val / train | epochs | CPU-min per seed |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for name, rungs in doc.get("results", {}).items():
        for rung in RUNGS:
            e = rungs.get(rung)
            if not e or not e["n_seeds"]:
                continue
            s, z = e["summary"], e["size"]
            ratio = "–" if s["first_over_protocol_best"] is None else f"{s['first_over_protocol_best']:.2f}"
            vt = "–" if s["val_over_train"] is None else f"{s['val_over_train']:.1f}"
            lines.append(f"| {name} | {e['label']} (`{rung}`) | {z['n_inputs']} – {z['hidden']} ({z['weights']:,}) | "
                         f"{e['n_seeds']} | {pps._ms(s['rmse_n'])} | {ratio} | {pps._ms(s['opr_pct'], digits=1)} | "
                         f"{s['train_loss']['mean']:.3g} / "
                         f"{s['val_loss']['mean']:.3g} | {vt} | {s['epochs']['mean']:.0f} | "
                         f"{s['cpu_s']['mean'] / 60:.1f} |")
        p = doc.get("paper", {}).get(name)
        if p:
            opr1 = p["opr_pct"] - p["opr_slope_pct_per_it"] * (p["best_iteration"] - 1.0)
            notes.append(f"The paper's {name} (Table 5/7 row Exp {p['exp']}) read as Fig. 16's straight lines: "
                         f"{p['rmse_n']:.2f} + {abs(p['rmse_slope_n_per_it']):.2f} x ({p['best_iteration']:.1f} - 1) "
                         f"= **{p['first_rmse_n']:.0f} N at iteration 1** and an OPR of {p['opr_pct']:.2f} - "
                         f"{p['opr_slope_pct_per_it']:.2f} x {p['best_iteration'] - 1.0:.1f} = **{opr1:.0f} %**; "
                         f"{p['first_rmse_n'] / p['rmse_n']:.1f} x "
                         f"its best. A drive of 0 V scores about {p['our_reference_rms_n']:.1f} N here (the RMS of the offset "
                         "reference it is compared with).")
    return "\n".join([*lines, "", "\n\n".join(notes)])


def figure(doc: dict[str, Any], path: Path) -> Path:
    """``--figure``: per config, the first network's RMSE (each seed and the mean) against its weights, with
    the loop's best at the config's size, the paper's best and its iteration 1 as Fig. 16 draws it, the
    reference's RMS; and its validation over training MSE. Refuses to replace a PNG this project did not write."""
    from matplotlib.figure import Figure

    from shaker_env.io import atomic_write_png, is_own_png

    if path.exists() and not is_own_png(path):
        raise ValueError(f"--figure {path}: a file this project did not write; refusing to overwrite")
    results = doc.get("results", {})
    fig = Figure(figsize=(10, 3.4 * max(1, len(results))), layout="constrained")
    axes = fig.subplots(max(1, len(results)), 2, squeeze=False)
    for (ax, ax2), (name, rungs) in zip(axes, results.items()):
        entries = [rungs[r] for r in RUNGS if rungs.get(r, {}).get("n_seeds")]
        for e in entries:
            w = e["size"]["weights"]
            ok = [x for x in e["seeds"] if "rmse_n" in x]
            ax.plot([w] * len(ok), [x["rmse_n"] for x in ok], "o", color="C0", alpha=0.4, ms=4)
            ax.plot(w, e["summary"]["rmse_n"]["mean"], "s", color="C0", ms=7)
            ax.annotate(f"{e['size']['n_inputs']}-{e['size']['hidden']}", (w, e["summary"]["rmse_n"]["mean"]),
                        textcoords="offset points", xytext=(6, 4), fontsize=7)
            if e["summary"]["val_over_train"] is not None:
                ax2.plot(w, e["summary"]["val_over_train"], "s", color="C1", ms=7)
        best = next((e["summary"]["protocol_best_rmse_n"] for e in entries if e["summary"]["protocol_best_rmse_n"]), None)
        if best:
            ax.axhline(best, color="C0", ls=":", label=f"our loop's best at (a), {best:.1f} N")
        p = doc.get("paper", {}).get(name)
        if p:
            ax.axhline(p["rmse_n"], color="C3", ls="--", label=f"paper's best (Table 5 Exp {p['exp']}), {p['rmse_n']:.1f} N")
            ax.axhline(p["first_rmse_n"], color="C3", ls="-.",
                       label=f"paper's iteration 1 (Fig. 16 reading), {p['first_rmse_n']:.0f} N")
            ax.axhline(p["our_reference_rms_n"], color="0.5", ls=":", label=f"a 0 V drive, {p['our_reference_rms_n']:.1f} N")
        ax.set(xscale="log", yscale="log", xlabel="network weights", ylabel="iteration-1 RMSE (N)",
               title=f"{name}: the first network against its size (squares: mean)")
        ax.legend(fontsize=7)
        ax2.set(xscale="log", yscale="log", xlabel="network weights", ylabel="validation / training MSE",
                title=f"{name}: how far the first network memorises its rows")
    return atomic_write_png(path, fig)


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    p = argparse.ArgumentParser(prog=GENERATOR, description=__doc__.splitlines()[0])
    p.add_argument("--configs", default="exp13", help=f"comma list among {','.join(pps.CONFIGS)} or config paths "
                   "(default: %(default)s)")
    p.add_argument("--rungs", default=",".join(RUNGS), help="comma list among %(default)s (default: all)")
    p.add_argument("--seeds", type=int, default=5, help="seeds per rung (default: %(default)s)")
    p.add_argument("--run-seeds", default=None, metavar="A:B", help="run only seeds A..B-1 (default: all)")
    p.add_argument("--epochs", type=int, default=10000, help="epoch cap (Table 2: 10000; default: %(default)s)")
    p.add_argument("--out", type=Path, default=Path("results/paper_first_network.json"))
    p.add_argument("--runs", type=Path, default=Path("runs/paper_first_network"), help="run directories")
    p.add_argument("--protocol", type=Path, default=Path("results/paper_protocol_stats.json"),
                   help="the statistics script's JSON, for the loop's best at the config's size")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="one more override for every run; repeatable")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--table", action="store_true", help="print docs/ilc.md's section from --out and run nothing")
    p.add_argument("--figure", type=Path, default=None, metavar="PNG",
                   help="draw results/paper_first_network.png from --out and run nothing")
    return p


def _read_own(path: Path) -> dict[str, Any]:
    """``--out`` as this script wrote it (``{}`` where absent); refused otherwise (the statistics script's rule)."""
    return pps.read_own_json(path, GENERATOR)


def main(argv: list[str] | None = None) -> int:
    """Run the first iterations; merge them into ``--out`` (other configs and rungs are kept)."""
    args = build_parser().parse_args(argv)

    def _main() -> int:
        if (args.table or args.figure is not None) and not args.out.is_file():
            raise ValueError(f"--out {args.out}: no such file to read (run the first iterations first)")
        if args.table:
            print(markdown_table(_read_own(args.out)))
            return 0
        if args.figure is not None:
            print(figure(_read_own(args.out), args.figure))
            return 0
        if args.seeds < 1 or args.epochs < 1:
            raise ValueError("--seeds and --epochs: expected >= 1")
        rungs = pps.parse_names(args.rungs, list(RUNGS), "--rungs")
        run_seeds = pps.parse_range(args.run_seeds, "--run-seeds")
        configs = pps.config_paths(args.configs)
        for c in configs:  # bad input: before any run
            for r in rungs:
                load_config(c, rung_overrides(r, args.epochs, args.overrides))
        _read_own(args.out)  # refused before any run, not after hours of them
        protocol = json.loads(args.protocol.read_text()).get("results", {}) if args.protocol.is_file() else {}
        for c in configs:
            name = load_config(c).name
            for r in rungs:
                e = run_rung(c, r, args.seeds, args.epochs, args.runs, args.overrides, run_seeds, not args.quiet)
                if not e["n_seeds"]:
                    print(f"{name}/{r}: no finished seed in {args.runs}; its entry is kept as it was", flush=True)
                    continue
                e["summary"] = summarise(e, protocol.get(name, {}).get("paper"))
                doc = _read_own(args.out)  # read again: another process may have added entries
                doc.update({"generator": GENERATOR, "definitions": DEFINITIONS,
                            "semantics": "scripts/paper_protocol_stats.py's `paper` variant with ilc.max_iterations=1"})
                doc.setdefault("results", {}).setdefault(name, {})[r] = e
                exp = pps._exp_number(name)
                if exp is not None:
                    rms = [s["reference_rms_n"] for s in e["seeds"] if s.get("reference_rms_n")]
                    doc.setdefault("paper", {})[name] = {**pps.paper_row(exp), "exp": exp,
                                                         "our_reference_rms_n": float(np.mean(rms))}
                atomic_write_json(args.out, doc)
                s = e["summary"]
                print(f"{name}/{r} ({e['n_seeds']} seeds): iteration 1 {s['rmse_n']['mean']:.2f} +- "
                      f"{s['rmse_n']['std'] or 0:.2f} N, val/train MSE {s['val_over_train']}", flush=True)
        return 0

    return run_cli(_main)


if __name__ == "__main__":
    raise SystemExit(main())
