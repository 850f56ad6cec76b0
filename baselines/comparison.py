"""Run several methods on several experiments and tabulate them (``scripts/compare.py``).

Each (config, method, repeat) becomes one run directory ``<out>/<experiment>/<method>[-r<k>]``
written by :func:`ilc_trainer.outputs.write_run`; an existing one is reused when its
``config.yaml`` matches the config that would be run (the ``output:`` section aside). Runs go
through a local process pool, each worker with ``torch.set_num_threads(1)`` (and ``ilc.threads=1``
in the trainer's stored config, since the trainer sets its own thread count). The table is then
built from the run directories only (:func:`ilc_trainer.outputs.read_run`), never from a method's
internals, and written as ``comparison.csv``, ``comparison.md`` and ``comparison_rmse.png``, with
every run's details in ``runs.md`` (:func:`ilc_trainer.report.write_comparison_report`).

Repeats: repeat ``k`` runs with ``seed = <config seed> + k`` (the paper averaged 10 repeats); the
table gives mean and sample standard deviation (ddof = 1). Methods in
:data:`baselines.registry.DETERMINISTIC` (and TWR with an exact inverse model) do not depend on the seed and run once per experiment.

``rmse_ratio_to_optimal`` is a method's mean RMSE over the optimum's RMSE on the same experiment
(the optimum is the best the linear model allows, so the ratio is >= 1); blank without ``optimal``
and where the optimum replicates the reference exactly (RMSE below :data:`EXACT_RMSE_REL` x the
reference RMS: a ratio to round-off would mean nothing).
"""

from __future__ import annotations

import csv
import io
import math
import re
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from baselines import registry
from baselines.common import EXACT_RMSE_REL
from ilc_trainer.config import load_config
from shaker_env.io import atomic_write_png, atomic_write_text

#: metric columns, in table order (all read from each run's metrics.json)
METRICS: tuple[str, ...] = ("rmse_n", "r", "e", "c", "opr_pct", "peak_displacement_m", "wall_s")
#: the CSV's columns without repeats (with repeats, ``n_runs`` and ``<metric>_std`` columns follow)
COLUMNS: tuple[str, ...] = ("experiment", "method", *METRICS, "rmse_ratio_to_optimal")
#: paper columns appended to every CSV row of an experiment that maps to the paper's Exp 1-16
PAPER_COLUMNS: tuple[str, ...] = ("paper_exp", "paper_rmse_n", "paper_opr_pct", "paper_iterations",
                                  "paper_r", "paper_e", "paper_c")
PAPER_LABEL = "paper (real references, MATLAB)"
#: the per-run details written beside the table
RUNS_REPORT = "runs.md"

#: Table 1 of the paper: Exp -> (motion type, frequency Hz, amplitude)
PAPER_TABLE1: dict[int, tuple[str, str, str]] = {
    1: ("Bouncing", "1", "Low"), 2: ("Bouncing", "1", "High"), 3: ("Bouncing", "1.5", "Low"),
    4: ("Bouncing", "1.5", "High"), 5: ("Bouncing", "2", "Low"), 6: ("Bouncing", "2", "High"),
    7: ("Bouncing", "2.5", "Low"), 8: ("Bouncing", "2.5", "High"), 9: ("Walking", "1.5", "-"),
    10: ("Walking", "1.75", "-"), 11: ("Walking", "2", "-"), 12: ("Walking", "2.25", "-"),
    13: ("Static random", "-", "Low"), 14: ("Static random", "-", "High"),
    15: ("In motion random", "-", "Low"), 16: ("In motion random", "-", "High"),
}
#: Table 5 of the paper (iterative ANN, mean of 10 repeats): Exp -> (RMSE N, OPR %, Iter.)
PAPER_TABLE5: dict[int, tuple[float, float, float]] = {
    1: (52.41, 26.77, 1.4), 2: (86.69, 17.65, 4.9), 3: (21.28, 50.63, 9.5), 4: (118.30, 5.15, 4.5),
    5: (26.17, 39.91, 3.6), 6: (38.51, 35.25, 18.2), 7: (38.13, 22.25, 5.5), 8: (44.32, 24.06, 7.3),
    9: (65.42, 13.17, 4.2), 10: (64.70, 14.43, 10.4), 11: (70.58, 16.41, 10.4), 12: (85.29, 12.53, 3.2),
    13: (15.07, 63.97, 11.5), 14: (70.06, 15.53, 2.6), 15: (75.53, 15.38, 11.0), 16: (131.07, 6.54, 9.2),
}
#: Table 6 of the paper: Exp -> (r, e, c); the paper's text gives no c for Exp 1-8 (None)
PAPER_TABLE6: dict[int, tuple[float, float, float | None]] = {
    1: (0.199, 0.146, None), 2: (0.176, 0.107, None), 3: (0.103, 0.147, None), 4: (0.282, 0.186, None),
    5: (0.104, 0.090, None), 6: (0.041, 0.059, None), 7: (0.129, 0.134, None), 8: (0.062, 0.068, None),
    9: (0.093, 0.157, 0.618), 10: (0.026, 0.085, 0.917), 11: (0.053, 0.109, 0.920), 12: (0.134, 0.125, 0.908),
    13: (0.036, 0.041, 0.934), 14: (0.088, 0.079, 0.937), 15: (0.109, 0.117, 0.845), 16: (0.263, 0.141, 0.782),
}


class CompareError(ValueError):
    """Bad input to a comparison (no configs, unknown method, bad option)."""


# -- planning ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Task:
    """One run: a config file, a method, a repeat and where its run directory goes."""

    config_path: str
    method: str
    experiment: str
    repeat: int
    run_dir: str
    overrides: tuple[str, ...] = ()
    force: bool = False


@dataclass
class Outcome:
    """What a worker reports back: ``status`` is ``"ran"``, ``"reused"`` or ``"failed"``."""

    task: Task
    status: str
    wall_s: float = 0.0
    error: str = ""


def paper_exp(experiment: str) -> int | None:
    """The paper's Exp number (1-16) for an experiment named ``exp13``, ``exp01``, ``Exp 5``, else None."""
    match = re.fullmatch(r"exp[ _-]?0*(\d+)", experiment.strip(), flags=re.IGNORECASE)
    if match and int(match.group(1)) in PAPER_TABLE5:
        return int(match.group(1))
    return None


def plan(config_paths: Sequence[str | Path], methods: Sequence[str], repeats: int = 1,
         out_dir: str | Path = "runs/compare", overrides: Sequence[str] = (), timesteps: int | None = None,
         force: bool = False) -> list[Task]:
    """All tasks of a comparison, validating the configs and the method names first.

    Raises:
        CompareError: no configs, an unknown method, ``repeats < 1`` or two configs with one name.
        ilc_trainer.config.ConfigError: a config (with ``overrides``) is invalid.
    """
    if not config_paths:
        raise CompareError("no config files given (or none matched the pattern)")
    if not methods:
        raise CompareError("no methods given; expected a comma list such as optimal,ilc,twr,sac")
    for m in methods:
        try:
            registry.check_method(m)
        except registry.UnknownMethodError as exc:
            raise CompareError(str(exc)) from None
    if repeats < 1:
        raise CompareError(f"--repeats: expected >= 1, got {repeats}")
    if timesteps is not None and timesteps < 1:
        raise CompareError(f"--timesteps: expected >= 1, got {timesteps}")
    tasks: list[Task] = []
    seen: dict[str, str] = {}
    for path in config_paths:
        cfg = load_config(path, list(overrides))
        name = cfg.name
        if name in seen:
            raise CompareError(f"{path}: experiment name {name!r} is also the name of {seen[name]}")
        seen[name] = str(path)
        for method in dict.fromkeys(methods):
            extra = registry.config_overrides(method)
            if method == "ilc":
                extra.append("ilc.threads=1")  # the pool is the parallelism; the trainer would set 2
            if timesteps is not None and method in registry.SB3_METHODS:
                extra.append(f"sb3.timesteps={timesteps}")
            # TWR is seed-independent unless its inverse model is deliberately perturbed (signs from the seed)
            seedless = method in registry.DETERMINISTIC or (method == "twr" and cfg.twr.model_error_pct == 0)
            n = 1 if seedless else repeats
            for k in range(n):
                suffix = f"-r{k}" if repeats > 1 and n > 1 else ""
                run_dir = Path(out_dir) / name / f"{method}{suffix}"
                seed = [f"seed={cfg.seed + k}"] if n > 1 else []
                tasks.append(Task(str(path), method, name, k, str(run_dir),
                                  (*overrides, *extra, *seed, f"output.dir={run_dir}"), force))
    return tasks


# -- running -------------------------------------------------------------------------------------
def _comparable(cfg_dict: dict[str, Any]) -> dict[str, Any]:
    """A stored or would-be config without the ``output:`` section (where it goes changes no result)."""
    return {k: v for k, v in cfg_dict.items() if k != "output"}


def reusable(run_dir: str | Path, config: Any) -> bool:
    """True when ``run_dir`` holds a finished run of exactly ``config`` (``output:`` aside)."""
    run_dir = Path(run_dir)
    if not (run_dir / "metrics.json").exists() or not (run_dir / "config.yaml").exists():
        return False
    try:
        stored = yaml.safe_load((run_dir / "config.yaml").read_text())
    except yaml.YAMLError:
        return False
    # A YAML round trip of the would-be config, so that floats and tuples compare like the stored ones.
    wanted = yaml.safe_load(yaml.safe_dump(config.to_dict(), sort_keys=False))
    return isinstance(stored, dict) and _comparable(stored) == _comparable(wanted)


def _worker_init() -> None:
    """Each worker: one torch thread (the pool provides the parallelism)."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def run_task(task: Task) -> Outcome:
    """Run (or reuse) one task and write its run directory; failures are reported, not raised."""
    from ilc_trainer.outputs import write_run

    t0 = time.perf_counter()
    try:
        cfg = load_config(task.config_path, list(task.overrides))
        if not task.force and reusable(task.run_dir, cfg):
            return Outcome(task, "reused", time.perf_counter() - t0)
        result = registry.run(task.method, cfg)
        write_run(result, cfg, task.run_dir, figures=cfg.output.figures)
        return Outcome(task, "ran", time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - one failed run must not lose the others
        return Outcome(task, "failed", time.perf_counter() - t0, f"{type(exc).__name__}: {exc}")


def execute(tasks: Sequence[Task], jobs: int = 2, progress: bool = True) -> list[Outcome]:
    """Run ``tasks`` over a local process pool of ``jobs`` workers (``jobs == 1``: in this process)."""
    from tqdm.auto import tqdm

    if jobs < 1:
        raise CompareError(f"--jobs: expected >= 1, got {jobs}")
    outcomes: list[Outcome] = []
    bar = tqdm(total=len(tasks), desc="compare", unit="run", disable=not progress)
    if jobs == 1:
        _worker_init()
        for task in tasks:
            outcomes.append(run_task(task))
            bar.update()
    else:
        import multiprocessing as mp

        # spawn: workers start clean (no inherited torch/OpenMP state or threads)
        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                                 initializer=_worker_init) as pool:
            futures = [pool.submit(run_task, t) for t in tasks]
            for fut in as_completed(futures):
                outcomes.append(fut.result())
                bar.update()
    bar.close()
    order = {t: i for i, t in enumerate(tasks)}
    return sorted(outcomes, key=lambda o: order[o.task])


# -- tabulating ----------------------------------------------------------------------------------
@dataclass
class Row:
    """One (experiment, method) line of the table: means, standard deviations and the runs behind it."""

    experiment: str
    method: str
    mean: dict[str, float] = field(default_factory=dict)
    std: dict[str, float] = field(default_factory=dict)
    n_runs: int = 0
    run_dirs: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _stats(values: Sequence[float]) -> tuple[float, float]:
    arr = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if arr.size == 0:
        return math.nan, math.nan
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else 0.0


def collect(tasks: Sequence[Task]) -> list[Row]:
    """Read the tasks' run directories back into table rows (missing ones become notes)."""
    from ilc_trainer.outputs import read_run

    groups: dict[tuple[str, str], list[Task]] = {}
    for t in tasks:
        groups.setdefault((t.experiment, t.method), []).append(t)
    rows: list[Row] = []
    per_run_rmse: dict[tuple[str, str], list[float]] = {}
    for (exp, method), group in groups.items():
        row = Row(exp, method)
        docs = []
        for t in group:
            try:
                docs.append(read_run(t.run_dir)["metrics"])
                row.run_dirs.append(t.run_dir)
            except (FileNotFoundError, ValueError, OSError) as exc:
                row.notes.append(f"missing run: {exc}")
        row.n_runs = len(docs)
        for key in METRICS:
            row.mean[key], row.std[key] = _stats([_as_float(d.get(key)) for d in docs])
        per_run_rmse[(exp, method)] = [_as_float(d.get("rmse_n")) for d in docs]
        row.mean["reference_rms_n"] = _stats([_as_float(d.get("reference_rms_n")) for d in docs])[0]
        if any(d.get("stroke_violated") for d in docs):
            fixes = sorted({str(d.get("stroke_fix", "?")) for d in docs if d.get("stroke_violated")})
            n_bad = sum(bool(d.get("stroke_violated")) for d in docs)
            row.notes.append(f"agent's drive left the stroke in {n_bad}/{len(docs)} run(s); fix: {', '.join(fixes)}")
        rows.append(row)
    optimum = {r.experiment: r for r in rows if r.method == "optimal" and r.n_runs}
    for row in rows:
        opt_row = optimum.get(row.experiment)
        opt = opt_row.mean["rmse_n"] if opt_row is not None else math.nan
        exact = opt_row is not None and not opt > EXACT_RMSE_REL * opt_row.mean["reference_rms_n"]
        if exact and row.method == "optimal":
            row.notes.append(f"the optimum reproduces the reference exactly (RMSE {opt:.2g} N): "
                             "RMSE / optimum is undefined for this experiment")
        if opt_row is None or exact or not np.isfinite(opt):
            row.mean["rmse_ratio_to_optimal"], row.std["rmse_ratio_to_optimal"] = math.nan, math.nan
        elif row.method == "optimal":
            row.mean["rmse_ratio_to_optimal"], row.std["rmse_ratio_to_optimal"] = 1.0, 0.0
        else:
            ratios = [v / opt for v in per_run_rmse[(row.experiment, row.method)]]
            row.mean["rmse_ratio_to_optimal"], row.std["rmse_ratio_to_optimal"] = _stats(ratios)
    return rows


def _as_float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _paper_values(experiment: str) -> dict[str, Any]:
    exp = paper_exp(experiment)
    if exp is None:
        return {c: "" for c in PAPER_COLUMNS}
    rmse, opr, it = PAPER_TABLE5[exp]
    r, e, c = PAPER_TABLE6[exp]
    return dict(zip(PAPER_COLUMNS, (exp, rmse, opr, it, r, e, "" if c is None else c)))


def _fmt(x: float, digits: int = 4) -> str:
    return "" if x is None or not np.isfinite(x) else f"{x:.{digits}g}"


def write_csv(rows: Sequence[Row], path: str | Path, repeats: int = 1) -> list[str]:
    """``comparison.csv``: one line per (experiment, method); returns the header."""
    header = list(COLUMNS)
    stat_keys = [*METRICS, "rmse_ratio_to_optimal"]
    if repeats > 1:
        header += ["n_runs"] + [f"{k}_std" for k in stat_keys]
    header += list(PAPER_COLUMNS)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        line: list[Any] = [row.experiment, row.method] + [_fmt(row.mean[k], 9) for k in stat_keys]
        if repeats > 1:
            line += [row.n_runs] + [_fmt(row.std[k], 9) for k in stat_keys]
        line += [_paper_values(row.experiment)[c] for c in PAPER_COLUMNS]
        writer.writerow(line)
    atomic_write_text(path, buf.getvalue())
    return header


def write_plot(rows: Sequence[Row], path: str | Path) -> Path:
    """``comparison_rmse.png``: grouped bars of RMSE per experiment per method (error bars: std)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    experiments = list(dict.fromkeys(r.experiment for r in rows))
    methods = list(dict.fromkeys(r.method for r in rows))
    by_key = {(r.experiment, r.method): r for r in rows}
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(experiments))
    fig, ax = plt.subplots(figsize=(min(14.0, max(6.0, 0.45 * len(experiments) * max(1, len(methods)) ** 0.5 + 2)), 4.5),
                           constrained_layout=True)
    for j, method in enumerate(methods):
        vals = [by_key[(e, method)].mean["rmse_n"] if (e, method) in by_key else np.nan for e in experiments]
        errs = [by_key[(e, method)].std["rmse_n"] if (e, method) in by_key else np.nan for e in experiments]
        errs = None if np.all(~np.isfinite(errs) | (np.asarray(errs) == 0)) else np.nan_to_num(errs)
        ax.bar(x + (j - (len(methods) - 1) / 2) * width, vals, width, yerr=errs, capsize=2, label=method)
    finite = [r.mean["rmse_n"] for r in rows if np.isfinite(r.mean["rmse_n"]) and r.mean["rmse_n"] > 0]
    if finite and max(finite) / min(finite) > 50:
        ax.set_yscale("log")  # the optimum and a poor agent can differ by orders of magnitude
        ax.set_ylim(bottom=max(min(finite), max(finite) * 1e-4) / 2)  # an exact optimum is not 1e-10 N of axis
    ax.set_xticks(x, experiments, rotation=45 if len(experiments) > 6 else 0)
    ax.set_ylabel("RMSE (N)")
    ax.set_title("RMSE per experiment and method (simulated shaker)", fontsize="medium")
    ax.legend(fontsize="small", ncols=min(len(methods), 6))
    atomic_write_png(path, fig)
    plt.close(fig)
    return Path(path)


def write_markdown(rows: Sequence[Row], path: str | Path, repeats: int = 1, plot_name: str | None = None,
                   outcomes: Sequence[Outcome] = (), budget: dict[str, Any] | None = None,
                   runs_report: str | None = None) -> Path:
    """``comparison.md``: the table, a summary per method, the paper's values, notes and the plot.

    ``runs_report`` names the per-run details file to link to (beside ``path``).
    """
    pm = " ± " if repeats > 1 else ""
    heads = ["experiment", "method", "RMSE (N)", "r", "e", "c", "OPR (%)", "peak disp. (m)", "wall (s)",
             "RMSE / optimum"]
    keys = ["rmse_n", "r", "e", "c", "opr_pct", "peak_displacement_m", "wall_s", "rmse_ratio_to_optimal"]
    digits = {"rmse_n": 4, "r": 3, "e": 3, "c": 3, "opr_pct": 3, "peak_displacement_m": 3, "wall_s": 3,
              "rmse_ratio_to_optimal": 4}

    def cell(row: Row, k: str) -> str:
        mean = _fmt(row.mean[k], digits[k])
        if pm and mean and row.n_runs > 1:
            return f"{mean}{pm}{_fmt(row.std[k], 2)}"
        return mean

    lines = ["# Method comparison", "",
             "Simulated replication of each experiment's reference by each method (the shaker model, "
             "synthetic references). " + (f"Mean ± sample std over {repeats} repeats (seed + k); "
                                         "seed-independent methods ran once. " if repeats > 1 else "")
             + "`RMSE / optimum` divides by the constrained optimum's RMSE on the same experiment "
               "(the best the linear model allows).", ""]
    if budget:
        lines += ["Budget: " + ", ".join(f"{k} = {v}" for k, v in budget.items()), ""]
    lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for row in rows:
        lines.append("| " + " | ".join([row.experiment, row.method] + [cell(row, k) for k in keys]) + " |")
    lines.append("")

    methods = list(dict.fromkeys(r.method for r in rows))
    lines += ["## Mean over experiments", "", "| method | experiments | RMSE (N) | OPR (%) | RMSE / optimum |",
              "|---|---|---|---|---|"]
    for method in methods:
        sel = [r for r in rows if r.method == method and r.n_runs]
        mean = {k: _stats([r.mean[k] for r in sel])[0] for k in ("rmse_n", "opr_pct", "rmse_ratio_to_optimal")}
        lines.append(f"| {method} | {len(sel)} | {_fmt(mean['rmse_n'])} | {_fmt(mean['opr_pct'])} | "
                     f"{_fmt(mean['rmse_ratio_to_optimal'])} |")
    lines.append("")

    exps = [(e, paper_exp(e)) for e in dict.fromkeys(r.experiment for r in rows)]
    exps = [(e, n) for e, n in exps if n is not None]
    if exps:
        lines += [f"## Reference values: {PAPER_LABEL}", "",
                  ("The paper's Tables 5 and 6 (iterative ANN, mean of 10 repeats) beside its row names. They "
                   "were obtained on the paper's *recorded* references with its MATLAB implementation, not on "
                   "the synthetic references above, so they show the order of magnitude only; they are not "
                   "comparable row by row. The paper's text gives no c for Exp 1-8 (left blank)."), "",
                  ("| experiment | paper row | motion | freq. (Hz) | amplitude | RMSE (N) | OPR (%) | Iter. | "
                   "r | e | c |"), "|" + "---|" * 11]
        for e, n in exps:
            motion, freq, amp = PAPER_TABLE1[n]
            rmse, opr, it = PAPER_TABLE5[n]
            r, ee, c = PAPER_TABLE6[n]
            lines.append(f"| {e} | Exp {n} | {motion} | {freq} | {amp} | {rmse:.2f} | {opr:.2f} | {it:.1f} | "
                         f"{r:.3f} | {ee:.3f} | {'' if c is None else f'{c:.3f}'} |")
        lines.append("")

    notes = [f"- {r.experiment} / {r.method}: {n}" for r in rows for n in r.notes]
    notes += [f"- {o.task.experiment} / {o.task.method} (r{o.task.repeat}): failed: {o.error}"
              for o in outcomes if o.status == "failed"]
    if notes:
        lines += ["## Notes", "", *notes, ""]
    if outcomes:
        n_ran = sum(o.status == "ran" for o in outcomes)
        n_reused = sum(o.status == "reused" for o in outcomes)
        lines += [f"Runs: {n_ran} ran, {n_reused} reused, {len(outcomes) - n_ran - n_reused} failed.", ""]
    if plot_name:
        lines += [f"![RMSE per experiment and method]({plot_name})", ""]
    if runs_report:
        lines += [f"Every run's metrics, acceptance and figures: [{runs_report}]({runs_report}).", ""]
    atomic_write_text(path, "\n".join(lines))
    return Path(path)


def compare(config_paths: Sequence[str | Path], methods: Sequence[str], repeats: int = 1,
            out_dir: str | Path = "runs/compare", overrides: Sequence[str] = (), timesteps: int | None = None,
            force: bool = False, jobs: int = 2, progress: bool = True) -> dict[str, Any]:
    """Plan, run (or reuse), read back and write ``comparison.{md,csv}`` and ``comparison_rmse.png``.

    Returns ``{"rows", "outcomes", "csv", "md", "png", "runs_md"}``.
    """
    tasks = plan(config_paths, methods, repeats, out_dir, overrides, timesteps, force)
    outcomes = execute(tasks, jobs=jobs, progress=progress)
    rows = collect(tasks)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    budget = {"repeats": repeats, **({"sb3 timesteps": timesteps} if timesteps else {}),
              **({"overrides": " ".join(overrides)} if overrides else {})}
    csv_path, md_path, png_path = out / "comparison.csv", out / "comparison.md", out / "comparison_rmse.png"
    write_csv(rows, csv_path, repeats)
    write_plot(rows, png_path)
    runs_md = write_runs_report([d for r in rows for d in r.run_dirs], out / RUNS_REPORT)
    write_markdown(rows, md_path, repeats, plot_name=png_path.name, outcomes=outcomes, budget=budget,
                   runs_report=runs_md.name if runs_md else None)
    return {"rows": rows, "outcomes": outcomes, "csv": csv_path, "md": md_path, "png": png_path, "runs_md": runs_md}


def write_runs_report(run_dirs: Sequence[str | Path], path: str | Path) -> Path | None:
    """Every run's metrics and figures in one Markdown file (:func:`ilc_trainer.report.write_comparison_report`)."""
    from ilc_trainer import report

    if not run_dirs:
        return None
    return report.write_comparison_report(list(run_dirs), path, title="Runs of the comparison")


def expand_configs(patterns: Iterable[str]) -> list[str]:
    """Glob-expand ``patterns`` (a shell may have expanded them already), keeping order, no duplicates.

    Raises:
        CompareError: a pattern matched no file.
    """
    import glob

    paths: list[str] = []
    for p in patterns:
        if any(ch in p for ch in "*?["):
            matches = sorted(glob.glob(p))
            if not matches:
                raise CompareError(f"--configs: pattern {p!r} matched no file")
            paths += matches
        else:
            paths.append(p)
    return list(dict.fromkeys(paths))
