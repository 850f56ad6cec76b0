"""Seed-aware statistics of the RL leaderboard: per-seed test means, mean and IQM with bootstrap intervals
over seeds x references, performance profiles and probability of improvement between rows (rliable).

    python scripts/rl_report.py --from-json results/rl_leaderboard.json --out results/rl_report

Input: a results JSON of ``scripts/rl_baselines.py`` (its ``runs``: one per row and seed, each with the
per-reference test ``scores``). A row is the score matrix ``X[seed, reference]`` (seeds = rliable's runs,
references = its tasks). Two bootstraps are reported, because they answer different questions here:

- ``seeds_x_refs`` (the headline, :func:`crossed_bootstrap`): each replicate draws the seeds (whole
  trained agents) with replacement and, independently, the references with replacement, and recomputes
  the metric on ``X[seeds*][:, refs*]``. Every reference of one seed is scored by the same agent, so a
  bad seed is bad on all of them; resampling whole seeds is what carries that seed variance into the
  interval (and resampling references, the variance of the reference draw).
- ``rliable`` (rliable's ``StratifiedBootstrap``: stratified by reference, the seeds resampled per
  reference; :func:`stratified_bootstrap`): rliable's estimator. It resamples the seed *independently
  for each reference*, which is right when each task is its own training run (Atari) but here averages
  a seed's offset over 400 independent draws: it is nearly as narrow as a t-interval over references
  and does not hold the seed variance. Kept for comparison with papers that use it.

With few seeds a percentile bootstrap over seeds is itself too narrow (the bootstrap variance of a
mean of S seeds is (S - 1) / S of the sample's, and its quantiles cannot leave the seeds' range), so
the Student-t interval over the per-seed means (``mean_t95_seeds``) is written beside it. A row with
one seed has no interval over seeds: :func:`row_statistics` refuses it, the report flags it.

Writes ``OUT.json`` (every number below, the bootstrap settings), ``OUT.md`` (the table),
``OUT_profiles.png`` (rliable's score distributions: fraction of (seed, reference) pairs above each
score, with its 95 % band) and ``OUT_poi.png`` (probability of improvement, row over column, with the
seeds x refs interval). ``--reps`` bootstrap replicates (default 10 000), ``--seed`` the bootstrap's.

``--agents-eval FILE[,FILE]`` (results JSONs of ``scripts/rl_agents_eval.py``: the saved agents scored on other
splits or ids, e.g. ``split="test_plant"``) adds one table per id and split (:func:`agents_eval_tables`):
a row with several agents gets the seeds x refs intervals, a row with one agent the bootstrap over the
references only (its interval holds no seed variance, and says so), each beside the same agents' mean
on the ``-v1`` test split.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shaker_env.io import atomic_write_png, atomic_write_text  # noqa: E402

#: rows that are not learned (no seed): reported without a seed interval
DETERMINISTIC = ("zero", "optimum")
#: the score thresholds of the performance profiles (0: zero drive, 1: the optimum)
TAUS = np.linspace(0.0, 1.0, 101)
#: replicates per chunk of the IQM bootstrap (bounds the memory to ~chunk x seeds x refs floats)
_CHUNK = 500


class ReportInputError(ValueError):
    """A results document or row cannot be reported; the message names the row and what was expected."""


def iqm(x: np.ndarray, axis: Any = None) -> np.ndarray:
    """The interquartile mean (25 % trimmed mean) over ``axis`` (default: every value): rliable's IQM."""
    from scipy.stats import trim_mean

    return trim_mean(x, proportiontocut=0.25, axis=axis)


def score_matrices(doc: dict, split: str = "test") -> dict[str, np.ndarray]:
    """``{row: X[seed, reference]}`` from a results document's runs, seeds in run order.

    Raises:
        ReportInputError: naming the row, for runs of one row on different references or another split.
    """
    out: dict[str, np.ndarray] = {}
    runs = doc.get("runs") or []
    for method in dict.fromkeys(r["method"] for r in runs):
        rows = [r for r in runs if r["method"] == method]
        if any(r.get("split", split) != split for r in rows):
            raise ReportInputError(f"row {method}: expected every run on the {split} split, got "
                                   f"{sorted({r.get('split') for r in rows})}")
        refs = [tuple(map(tuple, r["references"])) if "references" in r else None for r in rows]
        lengths = {len(r["scores"]) for r in rows}
        if len(lengths) != 1 or (refs[0] is not None and any(x != refs[0] for x in refs)):
            raise ReportInputError(f"row {method}: its seeds were scored on different references "
                                   f"(counts {sorted(lengths)}); expected the same references for every seed")
        out[method] = np.asarray([r["scores"] for r in rows], dtype=float)
    return out


def _resample_weights(rng: np.random.Generator, n: int, reps: int) -> np.ndarray:
    """``(reps, n)``: how often each of ``n`` items is drawn in each replicate of ``n`` draws with replacement."""
    return rng.multinomial(n, np.full(n, 1.0 / n), size=reps).astype(float)


def crossed_bootstrap(x: np.ndarray, statistic: str, reps: int = 10_000, seed: int = 0,
                      confidence: float = 0.95) -> tuple[float, tuple[float, float], np.ndarray]:
    """The seeds x references bootstrap of ``statistic`` (``"mean"`` or ``"iqm"``) of ``x[seed, reference]``.

    Each replicate draws ``S`` seeds and, independently, ``R`` references with replacement and
    recomputes the statistic over every (seed, reference) pair drawn; the interval is the percentile
    one. Returns ``(point, (lo, hi), replicates)``.

    Raises:
        ReportInputError: for fewer than 2 seeds or 2 references, or an unknown statistic.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 2:
        raise ReportInputError(f"crossed_bootstrap: expected scores[seed, reference] with >= 2 seeds and >= 2 "
                               f"references, got shape {x.shape}")
    s, r = x.shape
    rng = np.random.default_rng(seed)
    if statistic == "mean":
        ws, wr = _resample_weights(rng, s, reps), _resample_weights(rng, r, reps)
        # the mean of X[seeds*][:, refs*] is bilinear in the draw counts: no resampled copy needed
        boot = np.einsum("bi,ij,bj->b", ws, x, wr) / (s * r)
        point = float(x.mean())
    elif statistic == "iqm":
        boot = np.empty(reps)
        for start in range(0, reps, _CHUNK):
            n = min(_CHUNK, reps - start)
            si = rng.integers(0, s, size=(n, s))
            ri = rng.integers(0, r, size=(n, r))
            sample = x[si[:, :, None], ri[:, None, :]]  # (n, S, R)
            boot[start:start + n] = iqm(sample.reshape(n, -1), axis=1)
        point = float(iqm(x))
    else:
        raise ReportInputError(f"crossed_bootstrap: statistic: expected 'mean' or 'iqm', got {statistic!r}")
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha])
    return point, (float(lo), float(hi)), boot


def improvement_matrix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``C[i, j, r]`` = 1 if seed i of X beats seed j of Y on reference r, 0.5 on a tie, else 0."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape[1] != y.shape[1]:
        raise ReportInputError(f"probability of improvement: the rows have {x.shape[1]} and {y.shape[1]} "
                               "references; expected the same references")
    return (x[:, None, :] > y[None, :, :]) + 0.5 * (x[:, None, :] == y[None, :, :])


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = 10_000, seed: int = 0,
                               confidence: float = 0.95) -> tuple[float, tuple[float, float]]:
    """P(X > Y) per reference (Mann-Whitney over the two rows' seeds) averaged over the references, as
    rliable's ``metrics.probability_of_improvement``, with a seeds x references bootstrap interval:
    each replicate draws X's seeds, Y's seeds (independently: different agents) and the references
    (jointly: the rows are paired by reference)."""
    c = improvement_matrix(x, y)
    sx, sy, r = c.shape
    rng = np.random.default_rng(seed)
    wx, wy, wr = _resample_weights(rng, sx, reps), _resample_weights(rng, sy, reps), _resample_weights(rng, r, reps)
    boot = np.einsum("bi,bj,br,ijr->b", wx, wy, wr, c, optimize=True) / (sx * sy * r)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha])
    return float(c.mean()), (float(lo), float(hi))


def seed_t_interval(seed_means: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """The Student-t interval of the mean over seeds, from the per-seed means."""
    from scipy import stats

    m = np.asarray(seed_means, dtype=float)
    half = float(stats.t.ppf(0.5 + confidence / 2.0, len(m) - 1) * m.std(ddof=1) / math.sqrt(len(m)))
    return float(m.mean() - half), float(m.mean() + half)


def row_statistics(name: str, x: np.ndarray, reps: int = 10_000, seed: int = 0) -> dict[str, Any]:
    """Per-seed test means, mean and IQM with their seeds x refs bootstrap intervals, the t-interval over seeds.

    Raises:
        ReportInputError: ``row NAME: 1 seed ...`` for a row with fewer than 2 seeds (no interval over seeds).
    """
    x = np.asarray(x, dtype=float)
    if x.shape[0] < 2:
        raise ReportInputError(f"row {name}: {x.shape[0]} seed; an interval over seeds needs >= 2 seeds")
    mean, mean_ci, _ = crossed_bootstrap(x, "mean", reps, seed)
    point, iqm_ci, _ = crossed_bootstrap(x, "iqm", reps, seed)
    seed_means = x.mean(axis=1)
    return {"seeds": int(x.shape[0]), "references": int(x.shape[1]), "seed_means": [float(v) for v in seed_means],
            "seed_iqms": [float(iqm(v)) for v in x], "mean": mean, "mean_ci95": list(mean_ci),
            "iqm": point, "iqm_ci95": list(iqm_ci), "mean_t95_seeds": list(seed_t_interval(seed_means))}


def references_bootstrap(scores: np.ndarray, statistic: str, reps: int = 10_000, seed: int = 0,
                         confidence: float = 0.95) -> tuple[float, tuple[float, float]]:
    """The percentile bootstrap over references of one agent's ``statistic`` (``"mean"`` or ``"iqm"``).

    For a row with one seed: the interval holds the reference draw's variance only, not the seed's.

    Raises:
        ReportInputError: for fewer than 2 references or an unknown statistic.
    """
    x = np.asarray(scores, dtype=float).reshape(-1)
    if x.size < 2 or statistic not in ("mean", "iqm"):
        raise ReportInputError(f"references_bootstrap: expected >= 2 scores and 'mean' or 'iqm', got "
                               f"{x.size} scores and {statistic!r}")
    rng = np.random.default_rng(seed)
    if statistic == "mean":
        boot = _resample_weights(rng, x.size, reps) @ x / x.size
        point = float(x.mean())
    else:
        boot = np.concatenate([iqm(x[rng.integers(0, x.size, size=(min(_CHUNK, reps - i), x.size))], axis=1)
                               for i in range(0, reps, _CHUNK)])
        point = float(iqm(x))
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha])
    return point, (float(lo), float(hi))


def agents_eval_tables(doc: dict, reps: int = 10_000, seed: int = 0,
                       baseline: tuple[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """``{"ENV SPLIT": {row: stats}}`` of a ``scripts/rl_agents_eval.py`` results document.

    A row with >= 2 seeds gets :func:`row_statistics` (seeds x refs intervals); a row with one seed the
    bootstrap over references (``interval``: ``"references only (1 seed)"``). ``baseline_mean``: the
    same agents' mean on ``baseline`` (id, split), where the document holds it, so a drop is read on the
    same agents; by default each row's own training id's ``test`` split (its runs' ``train_env``, else
    ``ShakerForceRL-v1``), so an agent trained on ``-v2`` is read against its own test score.

    Raises:
        ReportInputError: naming the row, id and split, for seeds scored on different references.
    """
    runs = doc.get("runs") or []
    groups = list(dict.fromkeys((r["env_id"], r["split"]) for r in runs))
    runs = sorted(runs, key=lambda r: (str(r["method"]), int(r["seed"])))  # each row's seeds in order, as listed
    out: dict[str, dict[str, Any]] = {}
    for env, split in groups:
        sub = [r for r in runs if (r["env_id"], r["split"]) == (env, split)]
        try:
            matrices = score_matrices({"runs": sub}, split)
        except ReportInputError as exc:
            raise ReportInputError(f"{env} {split}: {exc}") from None
        table: dict[str, Any] = {}
        for name, x in sorted(matrices.items()):  # by name: every table in one order, whatever order the runs came in
            seeds = [r["seed"] for r in sub if r["method"] == name]
            if x.shape[0] >= 2:
                stats = row_statistics(name, x, reps, seed)
                stats["interval"] = "seeds x refs"
            else:
                mean, mean_ci = references_bootstrap(x[0], "mean", reps, seed)
                point, iqm_ci = references_bootstrap(x[0], "iqm", reps, seed)
                stats = {"seeds": 1, "references": int(x.shape[1]), "seed_means": [mean], "mean": mean,
                         "mean_ci95": list(mean_ci), "iqm": point, "iqm_ci95": list(iqm_ci),
                         "interval": "references only (1 seed)"}
            stats["seed_ids"] = seeds
            own = baseline or (next((r.get("train_env") for r in sub if r["method"] == name and r.get("train_env")),
                                    "ShakerForceRL-v1"), "test")
            base = {r["seed"]: r["mean_score"] for r in runs
                    if (r["env_id"], r["split"]) == own and r["method"] == name}
            if (env, split) != own and all(s in base for s in seeds):
                stats["baseline"] = f"{own[0]} {own[1]}"
                stats["baseline_mean"] = float(np.mean([base[s] for s in seeds]))
            table[name] = stats
        out[f"{env} {split}"] = table
    return out


def _rliable_metrics() -> Any:
    """``rliable.metrics`` (IQM, mean, probability of improvement), or one line saying why it cannot be imported."""
    try:
        from rliable import metrics
    except Exception as exc:  # noqa: BLE001  (a broken dependency fails with other errors than ImportError)
        raise ReportInputError(f"rliable cannot be imported ({type(exc).__name__}: {exc}); install the rl extra") from None
    return metrics


def stratified_bootstrap(x: np.ndarray, func: Any, reps: int = 10_000, seed: int = 0,
                         confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """rliable's ``StratifiedBootstrap`` (percentile, ``task_bootstrap=False``) of ``func(x)``.

    Each replicate draws, for every reference (task) on its own, ``S`` of that reference's seeds (runs)
    with replacement; ``func`` maps an ``(S, R)`` matrix to a 1-D array. Written here with numpy, not
    called from ``rliable.library``, because that module needs ``arch`` < 8 and ``pandas`` < 3 (arch 8
    dropped the ``random_state`` argument rliable 1.2 passes; arch 7 does not import under pandas 3);
    ``tests/integration/test_rl_report.py`` checks it against rliable's where rliable's imports. Returns
    ``(point, [lo, hi])``, each shaped like ``func``'s output.
    """
    x = np.asarray(x, dtype=float)
    s, r = x.shape
    rng = np.random.default_rng(seed)
    cols = np.arange(r)[None, :]
    boot = np.stack([np.atleast_1d(func(x[rng.integers(0, s, size=(s, r)), cols])) for _ in range(reps)])
    alpha = (1.0 - confidence) / 2.0
    return np.atleast_1d(func(x)), np.quantile(boot, [alpha, 1.0 - alpha], axis=0)


def rliable_intervals(matrices: dict[str, np.ndarray], reps: int, seed: int) -> dict[str, dict[str, Any]]:
    """rliable's stratified bootstrap (seeds resampled per reference) of rliable's mean and IQM."""
    metrics = _rliable_metrics()
    out: dict[str, dict[str, Any]] = {}
    for name, x in matrices.items():
        out[name] = {}
        for stat, func in (("mean", metrics.aggregate_mean), ("iqm", metrics.aggregate_iqm)):
            point, ci = stratified_bootstrap(x, func, reps, seed)
            out[name][stat] = float(point[0])
            out[name][f"{stat}_ci95"] = [float(ci[0, 0]), float(ci[1, 0])]
    return out


def score_distribution(x: np.ndarray, taus: np.ndarray = TAUS) -> np.ndarray:
    """rliable's score distribution: the fraction of the (seed, reference) scores above each tau."""
    return (np.asarray(x, dtype=float).reshape(-1)[None, :] > np.asarray(taus)[:, None]).mean(axis=1)


def performance_profiles(matrices: dict[str, np.ndarray], reps: int, seed: int) -> dict[str, dict[str, list]]:
    """The score distributions at :data:`TAUS` with a seeds x references 95 % percentile band."""
    out: dict[str, dict[str, list]] = {}
    for name, x in matrices.items():
        rng = np.random.default_rng(seed)
        s, r = x.shape
        boot = np.stack([score_distribution(x[np.ix_(rng.integers(0, s, s), rng.integers(0, r, r))])
                         for _ in range(reps)])
        lo, hi = np.quantile(boot, [0.025, 0.975], axis=0)
        out[name] = {"fraction_above": [float(v) for v in score_distribution(x)],
                     "ci95_lo": [float(v) for v in lo], "ci95_hi": [float(v) for v in hi]}
    return out


def report(doc: dict, reps: int = 10_000, seed: int = 0, profile_reps: int = 2000,
           use_rliable: bool = True) -> dict[str, Any]:
    """The report of a results document (see the module's docstring)."""
    matrices = score_matrices(doc)
    learned = {k: v for k, v in matrices.items() if k not in DETERMINISTIC}
    rows: dict[str, Any] = {}
    flagged: dict[str, str] = {}
    for name, x in matrices.items():
        if name in DETERMINISTIC:
            rows[name] = {"seeds": 0, "references": int(x.shape[1]), "mean": float(x.mean()), "iqm": float(iqm(x)),
                          "note": "deterministic: no seed"}
            continue
        try:
            rows[name] = row_statistics(name, x, reps, seed)
        except ReportInputError as exc:
            flagged[name] = str(exc)
            rows[name] = {"seeds": int(x.shape[0]), "references": int(x.shape[1]), "mean": float(x.mean()),
                          "iqm": float(iqm(x)), "note": str(exc)}
    multi = {k: v for k, v in learned.items() if k not in flagged}
    out: dict[str, Any] = {"env_id": doc.get("env_id"), "split": "test", "sources": doc.get("sources", []),
                           "bootstrap": {"reps": reps, "seed": seed, "interval": "percentile, 95 %",
                                         "seeds_x_refs": "seeds and references each drawn with replacement",
                                         "rliable": "rliable.library.get_interval_estimates: runs (seeds) "
                                                    "resampled per task (reference)"},
                           "rows": rows, "flagged": flagged}
    if use_rliable and multi:
        for name, stats in rliable_intervals(multi, reps, seed).items():
            rows[name]["rliable"] = stats
        out["profiles"] = {"taus": [float(t) for t in TAUS], "reps": profile_reps,
                           "rows": performance_profiles(multi, profile_reps, seed)}
        metrics = _rliable_metrics()
    poi: dict[str, dict[str, Any]] = {}
    for a in multi:
        for b in multi:
            if a == b:
                continue
            p, ci = probability_of_improvement(multi[a], multi[b], reps, seed)
            poi.setdefault(a, {})[b] = {"p": p, "ci95": list(ci)}
            if use_rliable:
                poi[a][b]["p_rliable"] = float(metrics.probability_of_improvement(multi[a], multi[b]))
    out["probability_of_improvement"] = poi
    return out


def _f(x: float) -> str:
    return f"{round(x, 3) + 0.0:.3f}"


def markdown(rep: dict) -> str:
    """The report's table (Markdown)."""
    lines = [f"# {rep['env_id']}: seed-aware test scores", "",
             "Generated by `scripts/rl_report.py` (do not edit by hand). Scores on every test reference; "
             f"95 % percentile bootstrap intervals ({rep['bootstrap']['reps']} replicates). **seeds × refs**: "
             "seeds (whole agents) and references drawn with replacement (holds the seed variance); "
             "**rliable**: rliable's stratified bootstrap (seeds resampled per reference: nearly blind to a "
             "seed's offset); **t over seeds**: Student-t over the per-seed means.", "",
             "| row | seeds | per-seed test means | mean (seeds × refs) | IQM (seeds × refs) | mean (t over seeds) "
             "| mean (rliable) | IQM (rliable) |", "|---|---|---|---|---|---|---|---|"]
    for name, r in rep["rows"].items():
        if "mean_ci95" not in r:
            lines.append(f"| {name} | {r['seeds'] or '–'} | – | {_f(r['mean'])} | {_f(r['iqm'])} | {r['note']} | | |")
            continue
        rl = r.get("rliable", {})

        def ci(v, key, stats=r):
            return f"{_f(stats[key])} ({_f(stats[key + '_ci95'][0])} – {_f(stats[key + '_ci95'][1])})" if v else "–"

        t = r["mean_t95_seeds"]
        lines.append(f"| {name} | {r['seeds']} | {', '.join(_f(v) for v in r['seed_means'])} | {ci(1, 'mean')} | "
                     f"{ci(1, 'iqm')} | {_f(t[0])} – {_f(t[1])} | {ci(rl, 'mean', rl)} | {ci(rl, 'iqm', rl)} |")
    poi = rep.get("probability_of_improvement") or {}
    if poi:
        names = list(poi)
        lines += ["", "Probability of improvement P(row > column), averaged over the references, with its "
                  "seeds × refs interval:", "", "| row \\ column | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        for a in names:
            cells = ["–" if a == b else f"{_f(poi[a][b]['p'])} ({_f(poi[a][b]['ci95'][0])} – {_f(poi[a][b]['ci95'][1])})"
                     for b in names]
            lines.append(f"| {a} | " + " | ".join(cells) + " |")
    if rep.get("flagged"):
        lines += ["", "Flagged: " + "; ".join(rep["flagged"].values())]
    for group, table in (rep.get("agents_eval") or {}).items():
        lines += ["", f"## {group}", "",
                  f"Generated from `{rep.get('agents_eval_source', '')}` (`scripts/rl_agents_eval.py`: the saved "
                  "agents, each scored on every reference of the split as `scripts/rl_evaluate.py` scores it). "
                  "95 % percentile bootstrap: seeds × refs for a row with several agents, over the references "
                  "only (no seed variance) for a row with one.", "",
                  "| row | seeds | per-seed means | mean (95 % CI) | IQM (95 % CI) | interval over | "
                  "the same agents' mean on the baseline |", "|---|---|---|---|---|---|---|"]
        for name, r in table.items():
            base = f"{_f(r['baseline_mean'])} ({r['baseline']})" if "baseline_mean" in r else "–"
            lines.append(f"| {name} | {', '.join(str(s) for s in r['seed_ids'])} | "
                         f"{', '.join(_f(v) for v in r['seed_means'])} | "
                         f"{_f(r['mean'])} ({_f(r['mean_ci95'][0])} – {_f(r['mean_ci95'][1])}) | "
                         f"{_f(r['iqm'])} ({_f(r['iqm_ci95'][0])} – {_f(r['iqm_ci95'][1])}) | "
                         f"{r['interval'].replace(' x ', ' × ')} | {base} |")
    return "\n".join(lines) + "\n"


def plot_profiles(rep: dict, path: Path) -> None:
    """The performance profiles with their 95 % bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    taus = rep["profiles"]["taus"]
    for name, p in rep["profiles"]["rows"].items():
        line, = ax.plot(taus, p["fraction_above"], label=f"{name} ({rep['rows'][name]['seeds']} seeds)")
        ax.fill_between(taus, p["ci95_lo"], p["ci95_hi"], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("score τ (0: zero drive, 1: optimum)")
    ax.set_ylabel("fraction of (seed, reference) scores > τ")
    ax.set_title(f"{rep['env_id']}: performance profiles, test split")
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_write_png(path, fig)
    plt.close(fig)


def plot_poi(rep: dict, path: Path) -> None:
    """P(row > column) as a heat map, each cell with its seeds x refs interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    poi = rep["probability_of_improvement"]
    names = list(poi)
    if not names:  # fewer than two rows with seeds: nothing to compare, no figure
        return
    p = np.array([[poi[a][b]["p"] if a != b else np.nan for b in names] for a in names])
    fig, ax = plt.subplots(figsize=(1.3 * len(names) + 2, 1.0 * len(names) + 1.5))
    im = ax.imshow(p, vmin=0, vmax=1, cmap="RdBu")
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            if a != b:
                lo, hi = poi[a][b]["ci95"]
                ax.text(j, i, f"{p[i, j]:.2f}\n[{lo:.2f}, {hi:.2f}]", ha="center", va="center", fontsize=6)
    ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.set_title("P(row > column), seeds × refs 95 % interval", fontsize=8)
    fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    atomic_write_png(path, fig)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--from-json", default="results/rl_leaderboard.json", help="a results JSON of rl_baselines.py")
    parser.add_argument("--out", default="results/rl_report")
    parser.add_argument("--reps", type=int, default=10_000)
    parser.add_argument("--profile-reps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--agents-eval", help="results JSONs of scripts/rl_agents_eval.py (comma-separated: "
                        "pooled): one table per id and split")
    args = parser.parse_args(argv)
    try:
        doc = json.loads(Path(args.from_json).read_text())
    except (OSError, ValueError) as exc:
        print(f"rl_report: --from-json {args.from_json}: cannot read the results JSON: {exc}", file=sys.stderr)
        return 2
    if not isinstance(doc, dict) or not isinstance(doc.get("runs"), list):
        print(f"rl_report: --from-json {args.from_json}: expected a results JSON with runs", file=sys.stderr)
        return 2
    try:
        rep = report(doc, args.reps, args.seed, args.profile_reps)
    except (ReportInputError, KeyError) as exc:
        print(f"rl_report: {args.from_json}: {exc}", file=sys.stderr)
        return 2
    if args.agents_eval:
        try:
            pooled: list[dict] = []
            for name in [n.strip() for n in args.agents_eval.split(",") if n.strip()]:
                extra = json.loads(Path(name).read_text())
                if not isinstance(extra, dict) or not isinstance(extra.get("runs"), list):
                    raise ReportInputError(f"{name}: expected a results JSON of scripts/rl_agents_eval.py (with runs)")
                pooled += extra["runs"]
            rep["agents_eval"] = agents_eval_tables({"runs": pooled}, args.reps, args.seed)
            rep["agents_eval_source"] = args.agents_eval
        except (OSError, ValueError, KeyError) as exc:
            print(f"rl_report: --agents-eval {args.agents_eval}: {exc}", file=sys.stderr)
            return 2
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out.with_suffix(".json"), json.dumps(rep, indent=1) + "\n")
    atomic_write_text(out.with_suffix(".md"), markdown(rep))
    plot_profiles(rep, out.with_name(out.name + "_profiles.png"))
    plot_poi(rep, out.with_name(out.name + "_poi.png"))
    for msg in rep["flagged"].values():
        print(f"rl_report: flagged: {msg}", file=sys.stderr)
    print(f"rl_report: wrote {out.with_suffix('.json')}, .md, _profiles.png, _poi.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
