"""The paper's protocol compared like with like: N repeats per config and variant, tests that are not circular,
the paper's Tables 5 and 7 beside ours.

    python scripts/paper_protocol_stats.py [--configs ci,exp13,exp11,exp06] [--variants paper,fresh_net,...] \\
        [--repeats 10] [--epochs 10000] [--out results/paper_protocol_stats.json] [--runs runs/paper_protocol_stats]
    python scripts/paper_protocol_stats.py --recompute   # the tests again from the recorded RMSEs; runs nothing
    python scripts/paper_protocol_stats.py --table       # the docs section (docs/ilc.md) from --out; runs nothing
    python scripts/paper_protocol_stats.py --figure results/paper_protocol_stats_size_ladder.png  # runs nothing

Every run goes through the sweep runner (:func:`shaker_sweep.comparison.plan` / ``execute``: repeat ``k``
runs with ``seed = <config seed> + k``, a finished run directory is reused), one process, one torch
thread. Each config takes ``configs/paper.yaml``'s ``ilc:`` semantics (random offsets around the previous
iteration's, no refinement, a plain FIFO, 3.7 V, 7 unimproved iterations, Matlab's training options,
``assessment: clipped``, Table 2's goal 0.01 and max_fail 500; :data:`PINNED`: no slew bound) at its own
(fast) network and buffer size (:data:`SIZE_KEYS` are kept from the config); ``--epochs`` caps the epochs
(Table 2: 10 000) and is written next to every number. Variants (:data:`VARIANTS`) change one reading of
the paper each, or one rung of the size ladder (:data:`SIZE_LADDER`, up to the paper's own size). The ``cumulative`` counter needs no runs: it is derived from the ``paper`` runs
(:func:`derive_cumulative`, labelled so). Each finished run's CPU seconds are kept in its directory
(:data:`CPU_FILE`) and summed per entry (``cpu_h``).

Per config and variant the JSON holds every repeat's seed, overrides and per-iteration RMSE, the machine
the runs were made on, mean +- sample std of the best RMSE, the best iteration and both slopes
(:data:`DEFINITIONS`), and ``statistics`` (:func:`entry_statistics`): the best iteration against its exact
i.i.d. distribution under the stop rule, a stratified permutation test of each repeat's iteration order,
the later/first ratio with its permutation null and a bootstrap CI, and the power of the test. The
paper's numbers are typed once, in :data:`PAPER_ROWS`.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from shaker_env.io import atomic_write_json  # noqa: E402
from shaker_run.cli_common import run_cli  # noqa: E402
from shaker_run.config import load_config  # noqa: E402
from shaker_run.figures import convergence_slopes, improving_mask  # noqa: E402
from shaker_sweep import comparison  # noqa: E402

GENERATOR = "scripts/paper_protocol_stats.py"
#: the configs, in the order they run (ci first: the cheapest)
CONFIGS: dict[str, str] = {"ci": "configs/ci.yaml", "exp13": "configs/exp13.yaml",
                           "exp11": "configs/exp11.yaml", "exp06": "configs/exp06.yaml"}
#: where the paper's ilc: semantics come from
PAPER_CONFIG = "configs/paper.yaml"
#: ilc keys that set the size (network, windows, buffer) or the machine: kept from each config
SIZE_KEYS: tuple[str, ...] = ("m", "decimation", "hidden", "buffer_size", "init_points", "threads", "device",
                              "time_budget_s", "train.epochs", "train.time_limit_s")
#: pinned in every run whatever paper.yaml says: the paper's drives are not slew-limited
PINNED: tuple[str, ...] = ("limits.max_slew_v_per_s=null",)
#: one reading of the paper each, on top of the paper's semantics
VARIANTS: dict[str, list[str]] = {
    "paper": [],                                              # paper.yaml's semantics, assessment clipped
    "safe": ["ilc.assessment=safe"],                          # the braked, scaled drive assessed and appended
    "fresh_net": ["ilc.train.warm_start=false"],              # a new network every iteration
    "ramp_0.1": ["ilc.init_ramp_fraction=0.1"],               # the initial buffer mostly noise
    "init_1000": ["ilc.init_points=1000"],                    # a short initial buffer
    "no_past_voltage": ["ilc.past_voltage=false"],            # diagnostic: past-voltage inputs zeroed
    # the readings the paper leaves open (issue 30, item 4)
    "no_clamp": ["ilc.rollout_clamp=false"],                  # the rollout's output not clamped to +-v_max
    "cumulative": ["ilc.unimproved_counter=cumulative"],      # the stop counts every unimproved iteration
    "offset_best": ["ilc.offset_center=best"],                # offsets around the best iteration's offset
    "raw_error": ["ilc.error_reference=raw"],                 # the error against the un-offset reference
    # the size ladder (issue 30, item 3): one size key changed each, the rest kept from the config
    "buffer_paper_iters": [],                                 # ilc.buffer_size per config: BUFFER_PAPER_ITERS
    "size_300_128": ["ilc.m=500", "ilc.decimation=5", "ilc.hidden=128"],  # 3 x 500 / 5 = 300 inputs
    "size_750_250": ["ilc.m=500", "ilc.decimation=2", "ilc.hidden=250"],  # 3 x 500 / 2 = 750 inputs
    # the paper's own size (Table 4): 1500 inputs, 500 hidden, k = 50 000; on the config's device (the CPU
    # here: slow, not wrong), or on a GPU with --set ilc.device=cuda
    "size_1500_500": ["ilc.m=500", "ilc.decimation=1", "ilc.hidden=500", "ilc.buffer_size=50000"],
}
#: the paper's training buffer length k (Table 4), points
PAPER_BUFFER_POINTS = 50_000
#: ``buffer_paper_iters``' ilc.buffer_size per config: a buffer holding as many of our iterations as the
#: paper's k = 50 000 holds of its own, ``k * our OPR / the paper's OPR`` (Table 5), to the hundred
#: (:func:`buffer_for_paper_iterations` on the config's ``paper`` runs; a test keeps the two equal). Fixed
#: here, not computed at run time: a run directory is reused only while its config is unchanged.
BUFFER_PAPER_ITERS: dict[str, int] = {"exp13": 60_400, "exp11": 53_700}
#: the size ladder's rungs in order (issue 30, item 3): (variant, label); the last is the paper's own size,
#: run on the config's device (a GPU with --set ilc.device=cuda makes it faster, not different)
SIZE_LADDER: tuple[tuple[str, str], ...] = (("paper", "(a) the config's size"),
                                            ("buffer_paper_iters", "(b) buffer holding the paper's iterations"),
                                            ("size_300_128", "(c) 300 inputs, 128 hidden"),
                                            ("size_750_250", "(c) 750 inputs, 250 hidden"),
                                            ("size_1500_500", "(d) the paper's 1500-500-1, k = 50 000"))
#: the configs the ladder is to be run on (>= 5 repeats per rung; issue 30, item 3)
LADDER_CONFIGS: tuple[str, ...] = ("exp13", "exp11")
#: the configs each open reading is to be run on (>= 5 repeats each; issue 30, item 4)
OPEN_READINGS: dict[str, tuple[str, ...]] = {v: ("exp13", "exp11") for v in
                                             ("no_clamp", "cumulative", "offset_best", "raw_error")}
#: what the statistics mean (written into the JSON)
DEFINITIONS: dict[str, str] = {
    "best_rmse_n": "lowest iteration RMSE of a run (as assessed: ilc.assessment), N",
    "best_iteration": "iteration of that RMSE (the first, if tied), 1-based",
    "first_rmse_n": "RMSE of iteration 1 (the first network's drive, as assessed), N; the paper's rows give it as "
                    "Fig. 16 draws the loop, a straight descent to the best (paper_first_rmse: Table 5 RMSE + "
                    "|Table 7 slope| x (best iteration - 1), from means of 10 repeats: an approximation)",
    "rmse_slope_n_per_it": "least-squares slope of RMSE against iteration over all iterations of a run, N/it",
    "rmse_slope_improving_n_per_it": "least-squares slope of RMSE against iteration over the successively "
                                     "improving iterations only (each one below every earlier one, the first "
                                     "included), N/it; runs with one such iteration have none",
    "statistics.iid_best_iteration": "the best iteration against its exact distribution for continuous i.i.d. "
        "iteration RMSEs under the run's stop rule (iid_best_iteration_pmf; both counter readings given): "
        "p_low / p_high = P(the mean best iteration of that many i.i.d. runs <= / >= the observed one); "
        "p_best_at_1_at_least = P(at least best_at_1 repeats best at iteration 1), binomial",
    "statistics.rank_test": "per repeat, of iterations 2..w (w = max_unimproved + 1: the iterations every run "
        "has whatever its order), how many are below iteration 1; combined over repeats by a stratified "
        "permutation test (sum of the counts, exact null: uniform on 0..w-1 per repeat)",
    "statistics.later_first_ratio": "per repeat, median RMSE of iterations 2..w over iteration 1; geometric mean "
        "over repeats, BCa bootstrap 95 % CI over repeats, stratified permutation null (each repeat's first value "
        "any of its w values)",
    "statistics.power": "the largest later/first ratio (smallest improvement) the rank test detects at one-sided "
        "alpha 0.05 with 80 % power from that many repeats: simulated with log-normal iteration noise of the "
        "reference's own SD",
    "mean_std": "mean and sample standard deviation (ddof 1) over the repeats",
}


def paper_semantics(paper_config: str | Path = PAPER_CONFIG) -> list[str]:
    """``paper.yaml``'s ``ilc:`` and ``limits:`` sections (and ``tolerance_n``) as overrides, without :data:`SIZE_KEYS`."""
    data = yaml.safe_load(Path(paper_config).read_text()) or {}
    out = []
    for item in (comparison._flatten("ilc", data.get("ilc", {})) + comparison._flatten("limits", data.get("limits", {}))
                 + comparison._flatten("tolerance_n", data["tolerance_n"])):
        key = item.split("=", 1)[0]
        if key.removeprefix("ilc.") not in SIZE_KEYS:
            out.append(item)
    return out


def config_variant(variant: str, name: str | None) -> list[str]:
    """The overrides of ``variant`` on config ``name``: :data:`VARIANTS`', and ``buffer_paper_iters``' buffer
    length for that config (:data:`BUFFER_PAPER_ITERS`)."""
    if variant != "buffer_paper_iters":
        return list(VARIANTS[variant])
    if name not in BUFFER_PAPER_ITERS:
        raise ValueError(f"--variants buffer_paper_iters: defined for {', '.join(BUFFER_PAPER_ITERS)} only (the "
                         f"buffer comes from that config's paper runs), not {name}")
    return [f"ilc.buffer_size={BUFFER_PAPER_ITERS[name]}"]


def variant_overrides(variant: str, epochs: int, extra: Sequence[str] = (), name: str | None = None) -> list[str]:
    """Every override of one variant's runs on config ``name``: the paper's semantics, the epoch cap, the
    variant (:func:`config_variant`), ``extra``."""
    base = paper_semantics()
    return [*base, *(p for p in PINNED if p not in base), f"ilc.train.epochs={epochs}", "output.figures=false",
            "output.rerun=off", *config_variant(variant, name), *extra]


def buffer_for_paper_iterations(entry: dict[str, Any], paper_opr_pct: float, n_samples: int) -> dict[str, Any]:
    """The buffer that holds as many of a config's iterations as the paper's k holds of its own.

    An iteration appends the samples within the tolerance: OPR x N points (N the reference's samples, the
    same for the paper's recording and our stand-in of its length). The paper's buffer holds
    k / (OPR_paper N) iterations; ours holds as many at ``k * OPR_ours / OPR_paper`` points, OPR_ours the
    mean over every iteration of ``entry``'s repeats (its ``paper`` runs)."""
    opr = np.concatenate([np.asarray(r["opr_pct"], dtype=float) for r in entry["repeats"] if r.get("opr_pct")])
    ours = float(opr.mean())
    held = PAPER_BUFFER_POINTS / (paper_opr_pct / 100.0 * n_samples)
    return {"paper_opr_pct": paper_opr_pct, "our_mean_opr_pct": ours, "n_samples": int(n_samples),
            "paper_iterations_held": held, "our_points_per_iteration": ours / 100.0 * n_samples,
            "buffer_size": int(round(PAPER_BUFFER_POINTS * ours / paper_opr_pct, -2))}


# -- the paper, typed once ---------------------------------------------------------------------------
#: Pelaez-Rodriguez et al. (2024), Table 5 ("Experimental force measurements": RMSE N, OPR %, Iter. = the
#: iteration of the best solution; each the mean of 10 repeats) and Table 7 ("Convergence analysis values":
#: RMSE slope N/it, OPR slope %/it), one row per experiment: exp -> (rmse_n, opr_pct, best_iteration,
#: rmse_slope_n_per_it, opr_slope_pct_per_it)
PAPER_ROWS: dict[int, tuple[float, float, float, float, float]] = {
    1: (52.41, 26.77, 1.4, -41.11, -6.48), 2: (86.69, 17.65, 4.9, -40.96, 1.52),
    3: (21.28, 50.63, 9.5, -35.56, 3.62), 4: (118.30, 5.15, 4.5, -92.55, -0.39),
    5: (26.17, 39.91, 3.6, -13.45, 3.42), 6: (38.51, 35.25, 18.2, -25.52, 1.54),
    7: (38.13, 22.25, 5.5, -29.05, 2.49), 8: (44.32, 24.06, 7.3, -32.44, 2.53),
    9: (65.42, 13.17, 4.2, -50.45, 3.66), 10: (64.70, 14.43, 10.4, -33.20, 0.67),
    11: (70.58, 16.41, 10.4, -15.14, 0.15), 12: (85.29, 12.53, 3.2, -41.47, 0.92),
    13: (15.07, 63.97, 11.5, -10.99, 3.33), 14: (70.06, 15.53, 2.6, -48.70, 1.71),
    15: (75.53, 15.38, 11.0, -51.11, 1.23), 16: (131.07, 6.54, 9.2, -39.62, 0.58),
}
#: the tables' "Mean" rows (a check on the typing: tests/integration/test_paper_protocol.py)
PAPER_MEANS = {"rmse_n": 62.72, "opr_pct": 23.73, "best_iteration": 7.34, "rmse_slope_n_per_it": -37.58}
#: repeats behind each of the paper's means (Section 5: "the experiments are repeated 10 times")
PAPER_REPEATS = 10


def paper_row(exp: int) -> dict[str, Any]:
    """One experiment's Table 5 and Table 7 values, with where they come from."""
    rmse_n, opr, it, slope, opr_slope = PAPER_ROWS[exp]
    return {"source": f"Table 5 and Table 7, row Exp {exp}", "rmse_n": rmse_n, "opr_pct": opr,
            "best_iteration": it, "rmse_slope_n_per_it": slope, "opr_slope_pct_per_it": opr_slope,
            "first_rmse_n": paper_first_rmse(exp)}


def paper_first_rmse(exp: int) -> float:
    """The paper's iteration-1 RMSE, N, as its Fig. 16 draws the loop (a straight descent to the best):
    Table 5's RMSE + |Table 7's slope| x (Table 5's best iteration - 1). From means of 10 repeats, so an
    approximation of the mean first RMSE, not a measurement."""
    rmse_n, _, it, slope, _ = PAPER_ROWS[exp]
    return rmse_n + abs(slope) * (it - 1.0)


# -- the i.i.d. reference: what the stop rule alone gives -----------------------------------------------
def stop_length(rmse_n: np.ndarray, max_unimproved: int, max_iterations: int, min_improvement: float = 0.0,
                counter: str = "reset") -> int:
    """How many of the iteration RMSEs ``rmse_n`` the loop's stop rule runs (``algorithm.run``'s rule;
    ``counter``: ``ilc.unimproved_counter``)."""
    best, unimproved = np.inf, 0
    for i, r in enumerate(rmse_n[:max_iterations]):
        if unimproved >= max_unimproved:
            return i
        improved = r < best * (1.0 - min_improvement)
        best = min(best, r)
        if counter == "reset":
            unimproved = 0 if improved else unimproved + 1
        else:
            unimproved += 0 if improved else 1
    return min(len(rmse_n), max_iterations)


def iid_best_iteration_pmf(max_unimproved: int, max_iterations: int, counter: str = "reset") -> np.ndarray:
    """Exact distribution of the best iteration for continuous i.i.d. iteration RMSEs under the stop rule:
    element ``n - 1`` is P(best iteration = n).

    Iteration ``n`` is a record (below every earlier one) with probability ``1/n``, independently of the
    others (Renyi). ``reset``: from a record at ``n`` the next one comes at ``n + j`` with probability
    ``n / ((n+j-1)(n+j))``, none within the next ``K = max_unimproved`` (the run stops, its best at ``n``)
    with ``n / (n+K)`` (the cap ``N`` ends the window at ``N``: ``n / N``). ``cumulative``: the run stops at
    its ``K``-th non-record; a forward pass over (non-records so far, last record) gives the best.
    """
    k, cap = int(max_unimproved), int(max_iterations)
    pmf = np.zeros(cap)
    if counter == "reset":
        reach = np.zeros(cap + 2)
        reach[1] = 1.0
        for n in range(1, cap + 1):
            if reach[n] == 0.0:
                continue
            last = min(n + k, cap)
            pmf[n - 1] = reach[n] * n / last  # no record in n+1 .. last
            for j in range(n + 1, last + 1):
                reach[j] += reach[n] * n / ((j - 1) * j)
        return pmf
    if counter != "cumulative":
        raise ValueError(f"counter: expected reset or cumulative, got {counter!r}")
    state = np.zeros((k + 1, cap + 1))  # [non-records so far, last record]; k non-records: stopped
    state[0, 1] = 1.0
    for n in range(2, cap + 1):
        live = state[:k].copy()
        state[:k] = 0.0
        state[:k, n] += live.sum(axis=1) / n          # a record at n
        state[1:k + 1] += live * (1.0 - 1.0 / n)      # a non-record: one more counted
    return state.sum(axis=0)[1:]


def iid_best_iteration_mean(max_unimproved: int, max_iterations: int, counter: str = "reset") -> float:
    """Exact mean best iteration for continuous i.i.d. iteration RMSEs (:func:`iid_best_iteration_pmf`)."""
    pmf = iid_best_iteration_pmf(max_unimproved, max_iterations, counter)
    return float(np.arange(1, pmf.size + 1) @ pmf)


def iid_summary(max_unimproved: int, max_iterations: int, counter: str = "reset") -> dict[str, float]:
    """Mean, SD and P(best = 1) of the i.i.d. best iteration, exact."""
    pmf = iid_best_iteration_pmf(max_unimproved, max_iterations, counter)
    n = np.arange(1, pmf.size + 1)
    mean = float(n @ pmf)
    return {"counter": counter, "mean": mean, "sd": float(np.sqrt(((n - mean) ** 2) @ pmf)),
            "p_best_at_1": float(pmf[0])}


def sum_pmf(pmf: np.ndarray, repeats: int) -> np.ndarray:
    """Distribution of the sum of ``repeats`` independent draws of ``pmf`` (support 0..; element s = P(sum = s))."""
    out = np.array([1.0])
    for _ in range(repeats):
        out = np.convolve(out, pmf)
    return out


def mean_of_iid_best(pmf: np.ndarray, repeats: int) -> dict[str, Any]:
    """The mean best iteration of ``repeats`` i.i.d. runs: its exact distribution's 95 % band and, as a
    function, the tail probabilities of an observed mean."""
    dist = sum_pmf(pmf, repeats)  # index s = sum of (best iteration - 1)
    cdf = np.cumsum(dist)
    lo = (int(np.searchsorted(cdf, 0.025)) + repeats) / repeats
    hi = (int(np.searchsorted(cdf, 0.975)) + repeats) / repeats
    return {"repeats": repeats, "band_95": [lo, hi], "_dist": dist}


def tails(dist: np.ndarray, observed_sum: float) -> dict[str, float]:
    """P(sum <= observed) and P(sum >= observed) of a distribution over 0, 1, 2, ...; an observed sum that
    is not an integer (a paper mean rounded to 0.1) is taken at its nearest integer."""
    s = int(round(observed_sum))
    return {"p_low": float(dist[:s + 1].sum()), "p_high": float(dist[s:].sum())}


# -- tests of each repeat's iteration order ------------------------------------------------------------
def order_window(max_unimproved: int, max_iterations: int) -> int:
    """How many first iterations every run has whatever its order: ``max_unimproved + 1`` (the stop needs
    ``max_unimproved`` unimproved iterations after iteration 1), or the cap if that is lower."""
    return min(int(max_unimproved) + 1, int(max_iterations))


def uncensored(rmse_n: Sequence[float], window: int) -> np.ndarray:
    """The first ``window`` (:func:`order_window`) iteration RMSEs: under i.i.d. iterations they are
    exchangeable with no conditioning on the stop; later ones exist only because of the order."""
    r = np.asarray(rmse_n, dtype=float)
    if r.size < window:
        raise ValueError(f"a run of {r.size} iterations: expected at least {window} (max_unimproved + 1)")
    return r[:window]


def later_first_log_ratios(window: np.ndarray) -> np.ndarray:
    """log(median of the others / the value) for each value of one repeat's window: element 0 is the
    observed later/first log ratio, all of them its permutation null (any value equally likely first)."""
    w = np.asarray(window, dtype=float)
    return np.array([np.log(np.median(np.delete(w, i)) / w[i]) for i in range(w.size)])


def order_tests(runs: Sequence[Sequence[float]], window: int, rng: np.random.Generator,
                null_draws: int = 200_000, bootstrap: int = 10_000) -> dict[str, Any]:
    """Is a later iteration better than the first more often (or by more) than chance? On each repeat's
    uncensored window (:func:`uncensored`, w = ``window`` iterations).

    * rank test: per repeat ``S`` = how many of iterations 2..w are below iteration 1; under i.i.d. (any
      order of the window equally likely) ``S`` is uniform on 0..w-1. Combined over repeats as a stratified
      permutation test (each repeat's window permuted within itself): the statistic is the sum of ``S``,
      its null distribution the exact convolution of the uniforms. ``p_better``: P(sum >= observed), the
      later iterations better; ``p_worse``: P(sum <= observed).
    * ratio: per repeat the median of iterations 2..w over iteration 1; over repeats their geometric mean,
      with a BCa bootstrap 95 % CI over repeats and its stratified permutation null (each repeat's first
      value drawn from its window: ``null_draws`` Monte-Carlo draws; the null mean is exact).
    """
    from scipy import stats as sps

    w = int(window)
    k = w - 1
    windows = [uncensored(r, w) for r in runs]
    s_obs = [int(np.sum(x[1:] < x[0])) for x in windows]
    dist = sum_pmf(np.full(w, 1.0 / w), len(windows))
    total = int(sum(s_obs))
    rank = {"window": w, "later_better_than_first": s_obs, "sum": total, "null_mean_sum": len(windows) * k / 2,
            "p_better": float(dist[total:].sum()), "p_worse": float(dist[:total + 1].sum()),
            "per_repeat_p_better": [(w - s) / w for s in s_obs]}
    logs = np.array([later_first_log_ratios(x) for x in windows])  # (repeats, w)
    observed = float(logs[:, 0].mean())
    draws = logs[np.arange(len(windows))[None, :], rng.integers(0, w, size=(null_draws, len(windows)))].mean(axis=1)
    if len(windows) > 1 and np.ptp(logs[:, 0]) > 0:
        ci = sps.bootstrap((logs[:, 0],), np.mean, n_resamples=bootstrap, method="BCa", random_state=rng).confidence_interval
        ci_95 = [float(np.exp(ci.low)), float(np.exp(ci.high))]
    else:
        ci_95 = [float(np.exp(observed))] * 2
    ratio = {"geometric_mean": float(np.exp(observed)), "ci_95_bca": ci_95,
             "null_geometric_mean": float(np.exp(logs.mean())),
             "p_better": float((1 + np.sum(draws <= observed)) / (1 + null_draws)),
             "p_worse": float((1 + np.sum(draws >= observed)) / (1 + null_draws)),
             "null_draws": null_draws, "bootstrap_resamples": bootstrap,
             "per_repeat": [float(np.exp(v)) for v in logs[:, 0]]}
    return {"rank_test": rank, "later_first_ratio": ratio}


def power(runs: Sequence[Sequence[float]], window: int, rng: np.random.Generator, alpha: float = 0.05,
          target: float = 0.8, repeats: int = 10, sims: int = 4000,
          ratios: Sequence[float] = tuple(np.round(np.arange(1.0, 0.49, -0.01), 2))) -> dict[str, Any]:
    """The smallest improvement of the later iterations over the first that the rank test (one-sided,
    ``alpha``) detects with probability ``target`` from ``repeats`` repeats, by simulation.

    Model: per repeat, log RMSE of iterations 1..w is a repeat level plus Gaussian noise of this
    reference's SD (pooled over repeats, from iterations 2..w, where an improvement would not show), and
    iterations 2..w are shifted by log(ratio). Common random numbers over the ratios.
    """
    w = int(window)
    windows = np.array([np.log(uncensored(r, w)) for r in runs])
    later = windows[:, 1:]
    dof = later.size - len(windows)
    sd = float(np.sqrt(np.sum((later - later.mean(axis=1, keepdims=True)) ** 2) / dof)) if dof > 0 else 0.0
    dist = sum_pmf(np.full(w, 1.0 / w), repeats)
    p_at_least = np.cumsum(dist[::-1])[::-1]  # P(sum >= s)
    noise = rng.standard_normal((sims, repeats, w)) * sd
    curve = []
    found = None
    for ratio in ratios:
        x = noise.copy()
        x[:, :, 1:] += np.log(ratio)
        s = np.sum(x[:, :, 1:] < x[:, :, :1], axis=(1, 2))
        pw = float(np.mean(p_at_least[s] <= alpha))
        curve.append([float(ratio), pw])
        if found is None and pw >= target:
            found = float(ratio)
    return {"test": "rank test (stratified permutation), one-sided 'later better'", "alpha": alpha,
            "power": target, "repeats": repeats, "simulations": sims, "log_rmse_sd": sd,
            "min_detectable_ratio": found, "curve": curve}


# -- summaries ---------------------------------------------------------------------------------------
def mean_std(values: Sequence[float | None]) -> dict[str, float | int | None]:
    """Mean, sample std and count of the defined values (``None`` where there are none)."""
    arr = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if arr.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(arr.mean()), "std": float(arr.std(ddof=1)) if arr.size > 1 else 0.0, "n": int(arr.size)}


def run_statistics(rmse_n: Sequence[float]) -> dict[str, float | None]:
    """One run's best RMSE, best iteration and both RMSE slopes (:data:`DEFINITIONS`)."""
    r = np.asarray(rmse_n, dtype=float)
    slopes = convergence_slopes([{"iteration": i + 1, "rmse_n": float(v)} for i, v in enumerate(r)])
    return {"best_rmse_n": float(r.min()), "best_iteration": int(np.argmin(r)) + 1, "first_rmse_n": float(r[0]),
            "rmse_slope_n_per_it": slopes["rmse_slope_n_per_it"],
            "rmse_slope_improving_n_per_it": slopes["rmse_slope_improving_n_per_it"]}


def entry_statistics(res: dict[str, Any], seed: int = 12345) -> dict[str, Any]:
    """The tests of one (config, variant) entry, from its repeats' recorded per-iteration RMSEs only: the
    i.i.d. reference of the best iteration (exact, for the entry's counter reading and the other), the
    order tests (:func:`order_tests`) and the power (:func:`power`). Deterministic (``seed``)."""
    rule = res["stop_rule"]
    k, cap = int(rule["max_unimproved"]), int(rule["max_iterations"])
    counter = rule.get("unimproved_counter", "reset")
    runs = [rep["rmse_n"] for rep in res["repeats"] if rep.get("rmse_n")]
    best = np.array([int(np.argmin(r)) + 1 for r in runs])
    pmf = iid_best_iteration_pmf(k, cap, counter)
    dist = sum_pmf(pmf, len(runs))
    p1 = float(pmf[0])
    from scipy.stats import binom

    at_1 = int(np.sum(best == 1))
    iid = {"counter": counter, "exact": iid_summary(k, cap, counter),
           "other_counter": iid_summary(k, cap, "cumulative" if counter == "reset" else "reset"),
           "observed_mean": float(best.mean()), "mean_band_95": mean_of_iid_best(pmf, len(runs))["band_95"],
           **tails(dist, float(best.sum() - len(runs))),
           "best_at_1": at_1, "p_best_at_1_at_least": float(binom.sf(at_1 - 1, len(runs), p1))}
    rng = np.random.default_rng(seed)
    w = order_window(k, cap)
    full = [r for r in runs if len(r) >= w]  # shorter: stopped by ilc.time_budget_s, not by the rule
    out = {"n_runs": len(runs), "iid_best_iteration": iid, "order_window": w, "n_short_runs": len(runs) - len(full)}
    if w < 2 or not full:
        return out
    return {**out, **order_tests(full, w, rng), "power": power(full, w, rng, repeats=len(full))}


#: how a derived entry was made (its ``derived`` field)
DERIVED_CUMULATIVE = "derived: truncation of the reset runs"
#: per-iteration lists of a repeat record, cut with its RMSEs
_PER_ITERATION = ("rmse_n", "safe_rmse_n", "opr_pct", "epochs", "train_stop")


def derive_cumulative(reset: dict[str, Any]) -> dict[str, Any] | None:
    """The ``cumulative`` entry of a config from its ``paper`` (reset-counter) entry, without new runs.

    ``ilc.unimproved_counter`` enters the loop only at its stop (``algorithm.run``: ``state.unimproved`` is
    read by the stop test alone; the RNG draws, offsets, training and buffer never see it), and the
    cumulative count is never below the reset one, so a cumulative run with the same seed is the reset run
    cut at its ``max_unimproved``-th unimproved iteration (:func:`stop_length`). Exact where that stop
    falls within the recorded iterations (always, for a reset run stopped by the rule or the cap): a repeat
    stopped by ``ilc.time_budget_s`` before its cumulative count is full is left out (the cumulative run
    would have gone on). Tested bit-equal against a real cumulative
    run (tests/integration/test_paper_protocol.py). ``None`` where ``reset`` has no finished repeat or is
    not a reset-counter entry."""
    import copy

    rule = dict(reset.get("stop_rule") or {})
    if not reset.get("n_repeats") or rule.get("unimproved_counter", "reset") != "reset":
        return None
    k, cap, gain = int(rule["max_unimproved"]), int(rule["max_iterations"]), float(rule.get("min_improvement", 0.0))
    records, left_out = [], []
    for rep in reset["repeats"]:
        if not rep.get("rmse_n"):
            continue
        r = np.asarray(rep["rmse_n"], dtype=float)
        n = stop_length(r, k, cap, gain, "cumulative")
        # exact where the cumulative stop falls within the run: one more (unimproved) iteration is not run
        if n == r.size and n < cap and stop_length(np.append(r, np.inf), k, cap, gain, "cumulative") > n:
            left_out.append(rep["repeat"])
            continue
        rec = {key: copy.deepcopy(v) for key, v in rep.items() if key not in _PER_ITERATION}
        rec.update({key: list(rep[key][:n]) for key in _PER_ITERATION if rep.get(key) is not None})
        rec.update({"status": "derived", "iterations_of_the_reset_run": int(r.size),
                    "stop_reason": (f"{k} iterations without improvement" if n < r.size else rep.get("stop_reason")),
                    "handed_out_rmse_n": None, "wall_s": None, "cpu_s": None, **run_statistics(rec["rmse_n"])})
        rec["improving_iterations"] = [i + 1 for i in np.flatnonzero(improving_mask(np.asarray(rec["rmse_n"])))]
        records.append(rec)
    res = {key: copy.deepcopy(v) for key, v in reset.items() if key not in ("repeats", "statistics")}
    res.update({"variant": "cumulative", "variant_overrides": VARIANTS["cumulative"], "derived": DERIVED_CUMULATIVE,
                "derived_from": "paper", "derived_left_out": left_out,
                "stop_rule": {**rule, "unimproved_counter": "cumulative"}, "n_repeats": len(records),
                "cpu_s_this_call": 0.0, "cpu_h": 0.0, "run_wall_s": [], "repeats": records})
    res.update(summarise(records))
    if records:
        res["statistics"] = entry_statistics(res)
    return res


def add_derived(results: dict[str, Any]) -> None:
    """A ``cumulative`` entry derived (:func:`derive_cumulative`) for every config with ``paper`` runs and no
    ``cumulative`` runs of its own (a measured entry is never replaced)."""
    for entries in results.values():
        own = entries.get("cumulative")
        if own is not None and not own.get("derived") and own.get("n_repeats"):
            continue
        derived = derive_cumulative(entries["paper"]) if "paper" in entries else None
        if derived is not None:
            entries["cumulative"] = derived


def summarise(stats: Sequence[dict[str, float | None]]) -> dict[str, Any]:
    """:func:`mean_std` of each statistic over runs."""
    return {key: mean_std([s[key] for s in stats]) for key in
            ("best_rmse_n", "best_iteration", "first_rmse_n", "rmse_slope_n_per_it", "rmse_slope_improving_n_per_it")}


def repeat_record(task: comparison.Task, outcome: comparison.Outcome) -> dict[str, Any]:
    """One repeat's record: seed, overrides, status, per-iteration RMSEs and the run's statistics."""
    from shaker_run.outputs import read_run

    cfg = comparison.task_config(task)
    rec: dict[str, Any] = {"repeat": task.repeat, "seed": cfg.seed, "overrides": list(task.overrides),
                           "status": outcome.status, "run_dir": Path(task.run_dir).name}
    if outcome.status == "failed":
        rec["error"] = outcome.error
        return rec
    metrics = read_run(task.run_dir)["metrics"]
    hist = metrics["history"]
    rec.update({"rmse_n": [h["rmse_n"] for h in hist], "safe_rmse_n": [h.get("safe_rmse_n") for h in hist],
                "opr_pct": [h["opr_pct"] for h in hist], "epochs": [h["epochs"] for h in hist],
                "train_stop": [h["train_stop"] for h in hist], "train_mse_v2": [h.get("train_loss") for h in hist],
                "val_mse_v2": [h.get("val_loss") for h in hist], "stop_reason": metrics.get("stop_reason"),
                "handed_out_rmse_n": metrics.get("handed_out_rmse_n"), "wall_s": metrics.get("wall_s"),
                **{"cpu_s": None, "machine": None, **_read_cpu_record(task.run_dir)},
                **run_statistics(rec_rmse := [h["rmse_n"] for h in hist])})
    rec["improving_iterations"] = [i + 1 for i in np.flatnonzero(improving_mask(np.asarray(rec_rmse)))]
    return rec


def entry_size(task: comparison.Task | dict[str, Any]) -> dict[str, Any]:
    """The network and buffer size of a task's (or a JSON entry's first repeat's) config: inputs, hidden
    units, buffer length, initial points, device."""
    from ilc_trainer.algorithm import observation_spec

    if isinstance(task, dict):
        path = Path(task["config"])
        cfg = load_config(path if path.is_absolute() else _ROOT / path,
                          [o for o in task["repeats"][0]["overrides"] if not o.startswith("output.dir=")])
    else:
        cfg = comparison.task_config(task)
    ilc = cfg.ilc
    return {"n_inputs": observation_spec(cfg).size, "m": ilc.m, "decimation": ilc.decimation, "hidden": ilc.hidden,
            "buffer_size": ilc.buffer_size, "init_points": ilc.init_points, "device": ilc.device}


#: written into a run directory by :func:`run_variant` once the run finished: its CPU seconds
CPU_FILE = "paper_protocol_cpu.json"
CPU_NOTE = ("process CPU time of the run's last attempt, in one process with one torch thread (an interrupted "
            "run that resumed counts its resumed part only)")


def _read_cpu_record(run_dir: str | Path) -> dict[str, Any]:
    """A finished run's :data:`CPU_FILE`: its CPU seconds and machine (``{}`` where it was not recorded)."""
    import json

    try:
        rec = json.loads((Path(run_dir) / CPU_FILE).read_text())
        return {"cpu_s": float(rec["cpu_s"]), "machine": rec.get("machine")}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def _runs_machine(records: Sequence[dict[str, Any]]) -> dict[str, Any] | list[dict[str, Any]] | None:
    """The machine the repeats ran on (:data:`CPU_FILE`): one record, a list where they differ, ``None``
    where none recorded it."""
    seen = []
    for r in records:
        m = r.get("machine")
        if m is not None and m not in seen:
            seen.append(m)
    return None if not seen else seen[0] if len(seen) == 1 else seen


def run_timed(task: comparison.Task, progress: bool = False) -> comparison.Outcome:
    """One task through the sweep runner in this process (jobs=1, so its CPU time is its own); a run that ran
    gets its CPU seconds and machine written into its directory (:data:`CPU_FILE`)."""
    c0 = time.process_time()
    outcome, = comparison.execute([task], jobs=1, progress=progress)
    if outcome.status == "ran":
        atomic_write_json(Path(task.run_dir) / CPU_FILE, {"cpu_s": time.process_time() - c0, "note": CPU_NOTE,
                                                             "machine": machine()})
    return outcome


def run_variant(config_path: str, variant: str, repeats: int, epochs: int, runs_dir: Path,
                extra: Sequence[str] = (), progress: bool = False, run_repeats: range | None = None) -> dict[str, Any]:
    """All repeats of one (config, variant) through the sweep runner, and their statistics.

    ``run_repeats``: run only these repeats (several processes can share the repeats); the statistics cover
    every repeat whose run directory is finished, the others are listed as ``missing_repeats``.
    """
    name = load_config(config_path).name
    overrides = variant_overrides(variant, epochs, extra, name)
    tasks = comparison.plan([config_path], ["ilc"], repeats=repeats, out_dir=runs_dir / variant, overrides=overrides)
    t0 = time.process_time()
    mine = [t for t in tasks if run_repeats is None or t.repeat in run_repeats]
    ran = {}
    for t in mine:
        ran[t.key] = run_timed(t, progress)
    from ilc_trainer import checkpoint  # torch: only where runs are read, not for --table

    records, missing, in_progress = [], [], []
    for t in tasks:
        outcome = ran.get(t.key)
        if outcome is None:
            rec = comparison.finished(t)
            if rec is None:
                missing.append(t.repeat)
                got = checkpoint.progress(Path(t.run_dir))
                if got is not None:  # cut short or still running: how far it got, apart from the statistics
                    in_progress.append({"repeat": t.repeat, **got})
                continue
            outcome = comparison.Outcome(t, "reused", 0.0, metrics=dict(rec.get("metrics") or {}))
        records.append(repeat_record(t, outcome))
    ok = [r for r in records if "rmse_n" in r]
    ilc = comparison.task_config(tasks[0]).ilc
    rule = {"max_unimproved": ilc.max_unimproved, "max_iterations": ilc.max_iterations,
            "min_improvement": ilc.min_improvement, "unimproved_counter": ilc.unimproved_counter}
    cpu = [r.get("cpu_s") for r in ok]
    res = {"config": config_path, "variant": variant, "variant_overrides": config_variant(variant, name),
            "epoch_cap": epochs, "goal_v2": ilc.train.goal, "max_fail": ilc.train.max_fail,
            "assessment": ilc.assessment, "warm_start": ilc.train.warm_start, "past_voltage": ilc.past_voltage,
            "init_points": ilc.init_points, "init_ramp_fraction": ilc.init_ramp_fraction,
            "rollout_clamp": ilc.rollout_clamp, "error_reference": ilc.error_reference,
            "offset_center": ilc.offset_center, "stop_rule": rule,
            "n_repeats": len(ok), "n_failed": len(records) - len(ok), "missing_repeats": missing,
            "in_progress": in_progress,
            "cpu_s_this_call": time.process_time() - t0,
            "run_wall_s": [r.get("wall_s") for r in ok],
            "cpu_h": sum(cpu) / 3600.0 if cpu and None not in cpu else None, "size": entry_size(tasks[0]),
            "machine": _runs_machine(ok) or (machine() if mine else None), **summarise(ok), "repeats": records}
    if ok:
        res["statistics"] = entry_statistics(res)
    return res


def machine() -> dict[str, Any]:
    """Where the runs were made: float32 training differs in its last bits across CPUs (issue 30: one ci
    repeat gave another best iteration on another machine with the same seed)."""
    import platform

    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as umath  # type: ignore[no-redef]
    features = getattr(umath, "__cpu_features__", {})
    return {"cpu": cpu, "machine": platform.machine(), "python": platform.python_version(),
            "numpy": np.__version__, "numpy_simd": sorted(k for k, v in features.items() if v),
            "torch": torch.__version__, "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "torch_threads": torch.get_num_threads()}


def _p(value: float) -> str:
    """A p-value in two significant digits."""
    return f"{value:.2g}"


def _ms(d: dict[str, Any], of: int | None = None, digits: int = 2) -> str:
    if d.get("mean") is None:
        return "–"
    text = f"{d['mean']:.{digits}f}" + (f" ± {d['std']:.{digits}f}" if d["n"] > 1 else "")
    return text + (f" ({d['n']} of {of} repeats)" if of is not None and d["n"] < of else "")


def paper_vs_iid(max_unimproved: int = 7, max_iterations: int = 100, counter: str = "reset") -> dict[str, Any]:
    """The paper's Table 5 best iterations against the i.i.d. stop rule (``counter``: either reading of it):
    the mean over all its runs, and each experiment's mean of :data:`PAPER_REPEATS` against the exact 95 %
    band of such a mean."""
    pmf = iid_best_iteration_pmf(max_unimproved, max_iterations, counter)
    band = mean_of_iid_best(pmf, PAPER_REPEATS)["band_95"]
    runs = PAPER_REPEATS * len(PAPER_ROWS)
    its = {exp: row[2] for exp, row in PAPER_ROWS.items()}
    mean = float(np.mean(list(its.values())))
    return {"counter": counter, "runs": runs, "mean_best_iteration": mean, "iid_mean": float(np.arange(1, pmf.size + 1) @ pmf),
            **tails(sum_pmf(pmf, runs), mean * runs - runs), "band_95_mean_of_10": band,
            "outside_band": {f"Exp {e}": v for e, v in its.items() if not band[0] <= v <= band[1]}}


def _exp_number(name: str) -> int | None:
    return int(name[3:]) if name.startswith("exp") and name[3:].isdigit() and int(name[3:]) in PAPER_ROWS else None


def markdown_table(doc: dict[str, Any]) -> str:
    """The paper-protocol numbers of docs/ilc.md from a written JSON (``--table``): our runs against the i.i.d.
    stop rule and the order tests, the paper's Tables 5 and 7 beside each measured experiment, the open
    readings and whether they ran, and the per-reference findings. Every number is the JSON's (or
    :data:`PAPER_ROWS`')."""
    results = doc.get("results", {})
    head = ("| config / variant | repeats | epoch cap | best RMSE (N) | best iteration (i.i.d. 95 % band) | "
            "P(i.i.d. mean ≤ / ≥) | best at it. 1 (P ≥, i.i.d.) | later below it. 1 | rank test p: better / worse | "
            "later / it. 1 (95 % CI) | i.i.d. null ratio | ratio p: better / worse | detectable ratio | "
            "RMSE slope, all its (N/it) | RMSE slope, improving its (N/it) |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    findings = []
    for name, entries in results.items():
        for variant, r in entries.items():
            st = r.get("statistics")
            if not r.get("n_repeats") or st is None or "rank_test" not in st:
                continue
            iid, rank, ratio, pw = st["iid_best_iteration"], st["rank_test"], st["later_first_ratio"], st["power"]
            n = st["n_runs"]
            det = "–" if pw["min_detectable_ratio"] is None else f"{pw['min_detectable_ratio']:.2f}"
            lines.append(
                f"| {name} / `{variant}`{' (derived)' if r.get('derived') else ''} | {r['n_repeats']} | "
                f"{r['epoch_cap']} | {_ms(r['best_rmse_n'])} | "
                f"{_ms(r['best_iteration'])} ({iid['mean_band_95'][0]:.1f}–{iid['mean_band_95'][1]:.1f}) | "
                f"{_p(iid['p_low'])} / {_p(iid['p_high'])} | {iid['best_at_1']} of {n} ({_p(iid['p_best_at_1_at_least'])}) | "
                f"{rank['sum']} of {n * (rank['window'] - 1)} | {_p(rank['p_better'])} / {_p(rank['p_worse'])} | "
                f"{ratio['geometric_mean']:.2f} ({ratio['ci_95_bca'][0]:.2f}–{ratio['ci_95_bca'][1]:.2f}) | "
                f"{ratio['null_geometric_mean']:.2f} | {_p(ratio['p_better'])} / {_p(ratio['p_worse'])} | {det} | "
                f"{_ms(r['rmse_slope_n_per_it'])} | {_ms(r['rmse_slope_improving_n_per_it'], r['n_repeats'])} |")
            if variant != "paper":
                continue
            # the question is the paper's claim, one-sided: do later iterations beat the first? The rank test
            # answers it (chosen before looking); the ratio test and the other side are reported beside it.
            shift = f"later/first {ratio['geometric_mean']:.2f} ({ratio['ci_95_bca'][0]:.2f}–{ratio['ci_95_bca'][1]:.2f})"
            if rank["p_better"] < 0.05:
                verdict = (f"later iterations beat the first beyond chance (rank test p = {_p(rank['p_better'])}, "
                           f"ratio test p = {_p(ratio['p_better'])}), by little: {shift}")
            elif rank["p_worse"] < 0.05:
                verdict = (f"no improvement: the later iterations are worse than the first beyond chance "
                           f"(rank test p = {_p(rank['p_worse'])} for worse), {shift}")
            else:
                verdict = (f"no departure from i.i.d. iterations detected (rank test p = {_p(rank['p_better'])}), "
                           f"{shift}: a failure to reject, not evidence of no improvement (80 % power only at a "
                           f"ratio of {det} or lower)")
            exp = _exp_number(name)
            paper = "" if exp is None else (f"; the paper's Exp {exp}: best at iteration {PAPER_ROWS[exp][2]:.1f}, "
                                            f"slope {PAPER_ROWS[exp][3]:.2f} N/it")
            findings.append(
                f"- **{name}**: {verdict}; best at iteration 1 in {iid['best_at_1']} of {n} (i.i.d.: P = "
                f"{_p(iid['p_best_at_1_at_least'])} for that many or more), mean best iteration "
                f"{r['best_iteration']['mean']:.2f} (i.i.d. P = {_p(iid['p_low'])} as low, {_p(iid['p_high'])} as "
                f"high){paper}.")
    iid0 = {c: iid_summary(7, 100, c) for c in ("reset", "cumulative")}
    out = ["For continuous i.i.d. iteration RMSEs the stop rule alone (7 unimproved, cap 100) puts the best at "
           f"iteration {iid0['reset']['mean']:.3f} on average (SD {iid0['reset']['sd']:.2f}) with the counter "
           f"reset on improvement and {iid0['cumulative']['mean']:.2f} (SD {iid0['cumulative']['sd']:.2f}) with a "
           f"cumulative counter; P(best = 1) = {iid0['reset']['p_best_at_1']:.3f} under both (exact; tested against "
           "simulation).", "", *lines, ""]
    pv = paper_vs_iid()
    rows = ["| experiment | RMSE (N): paper / ours | best iteration: paper / ours | paper's mean of 10 within the "
            "i.i.d. 95 % band | RMSE slope (N/it): paper / ours all / ours improving | iteration-1 RMSE (N): paper "
            "(Fig. 16 reading) / ours | iteration 1 over the best: paper / ours |", "|---|---|---|---|---|---|---|"]
    for name, entries in results.items():
        exp, r = _exp_number(name), entries.get("paper")
        if exp is None or not r or not r.get("n_repeats"):
            continue
        row = paper_row(exp)
        inside = pv["band_95_mean_of_10"][0] <= row["best_iteration"] <= pv["band_95_mean_of_10"][1]
        rows.append(f"| {name} (Table 5/7 row Exp {exp}) | {row['rmse_n']:.2f} / {_ms(r['best_rmse_n'])} | "
                    f"{row['best_iteration']:.1f} / {_ms(r['best_iteration'])} | {'yes' if inside else 'no'} | "
                    f"{row['rmse_slope_n_per_it']:.2f} / {_ms(r['rmse_slope_n_per_it'])} / "
                    f"{_ms(r['rmse_slope_improving_n_per_it'], r['n_repeats'])} | {row['first_rmse_n']:.0f} / "
                    f"{_ms(r['first_rmse_n'])} | {row['first_rmse_n'] / row['rmse_n']:.1f} / "
                    f"{r['first_rmse_n']['mean'] / r['best_rmse_n']['mean']:.2f} |")
    band = pv["band_95_mean_of_10"]
    outside = ", ".join(f"{v:.1f}" for v in pv["outside_band"].values())
    out += [*rows, "", f"The paper's Table 5: mean best iteration {pv['mean_best_iteration']:.2f} over its "
            f"{pv['runs']} runs (P = {_p(pv['p_high'])} of a mean that high under i.i.d. iterations); "
            f"{len(pv['outside_band'])} of its {len(PAPER_ROWS)} means of {PAPER_REPEATS} repeats ({outside}) lie "
            f"outside the i.i.d. 95 % band for such a mean ({band[0]:.1f}–{band[1]:.1f}).", ""]
    pc = paper_vs_iid(counter="cumulative")
    out[-1:] = [f"Read with a cumulative counter the paper's loop is further from i.i.d. iterations: P = "
                f"{_p(pc['p_high'])} of a mean as high, and {len(pc['outside_band'])} of the {len(PAPER_ROWS)} means "
                f"outside that reading's band ({pc['band_95_mean_of_10'][0]:.1f}–{pc['band_95_mean_of_10'][1]:.1f}).", ""]
    first = sorted(paper_first_rmse(e) / PAPER_ROWS[e][0] for e in PAPER_ROWS)
    ours = [r["first_rmse_n"]["mean"] / r["best_rmse_n"]["mean"] for entries in results.values()
            if (r := entries.get("paper")) and r.get("n_repeats") and r.get("first_rmse_n", {}).get("mean")]
    if ours:
        out[-1:] = [f"Read as its Fig. 16 draws the loop (a straight descent from iteration 1 to the best), the paper's "
                    f"iteration 1 lies {first[0]:.1f}–{first[-1]:.1f} times above its best over its {len(first)} "
                    f"experiments (median {float(np.median(first)):.1f}); ours, at the configs' sizes, "
                    f"{min(ours):.2f}–{max(ours):.2f} times: our loop starts where the paper's ends.", ""]
    opened = ["| open reading (issue 30) | key | on | status |", "|---|---|---|---|"]
    for v, configs in OPEN_READINGS.items():
        done = [f"{c}: {_entry_status(results[c][v])}" if results.get(c, {}).get(v, {}).get("n_repeats")
                else f"{c}: not run" for c in configs]
        done = [d + _estimate_text(results, c, v) for d, c in zip(done, configs)]
        opened.append(f"| `{v}` | `{' '.join(VARIANTS[v])}` | {', '.join(configs)} | {'; '.join(done)} |")
    out += [*opened, "", *ladder_table(results), "", *findings]
    return "\n".join(out)


def _weights(size: dict[str, Any]) -> int:
    """A one-hidden-layer network's weights and biases."""
    return int(size["n_inputs"] * size["hidden"] + 2 * size["hidden"] + 1)


def _modelled_run_s(results: dict[str, Any], name: str, variant: str) -> tuple[float, float] | None:
    """``(seconds, factor)``: one run of ``variant`` on ``name`` as the mean wall of the config's ``paper`` runs
    scaled by ``factor``, the training work (weights x buffer rows) against the ``paper`` size; ``None``
    without ``paper`` runs."""
    base = results.get(name, {}).get("paper") or {}
    walls = [w for w in base.get("run_wall_s", []) if w]
    if not walls or "size" not in base:
        return None
    size = dict(base["size"])
    if variant == "buffer_paper_iters" and name in BUFFER_PAPER_ITERS:
        size["buffer_size"] = BUFFER_PAPER_ITERS[name]
    for key in VARIANTS.get(variant, []):
        k, _, v = key.partition("=")
        if k in ("ilc.hidden", "ilc.decimation", "ilc.m", "ilc.buffer_size"):
            size[k.removeprefix("ilc.")] = int(v)
    size["n_inputs"] = 3 * size["m"] // size["decimation"]
    factor = _weights(size) * size["buffer_size"] / (_weights(base["size"]) * base["size"]["buffer_size"])
    return float(np.mean(walls)) * factor, factor


def _measured_cpu_s(results: dict[str, Any], name: str, variant: str) -> float | None:
    """The mean measured CPU seconds of one run of ``variant`` on ``name``, or ``None`` if none was measured."""
    cpu = [x.get("cpu_s") for x in (results.get(name, {}).get(variant) or {}).get("repeats", []) if x.get("cpu_s")]
    return float(np.mean(cpu)) if cpu else None


def cpu_estimate(results: dict[str, Any], name: str, variant: str, repeats: int = 5) -> dict[str, Any] | None:
    """A rough CPU-hours estimate of ``repeats`` runs of ``variant`` on ``name`` not measured yet: the
    variant's own measured CPU per run where some ran, else the mean wall of the config's ``paper`` runs (at
    nice 19 on the shared machine: above their CPU) scaled by the training work, weights x buffer rows,
    against the ``paper`` size (an overestimate where the simulation, which does not scale, dominates).
    Where the variant was measured on other configs, that model is corrected by its error there
    (``calibration``: measured CPU over modelled seconds per run, averaged over those configs)."""
    r = results.get(name, {}).get(variant) or {}
    todo = repeats - int(r.get("n_repeats") or 0)
    if todo <= 0:
        return None
    measured = _measured_cpu_s(results, name, variant)
    if measured is not None:
        return {"cpu_h": todo * measured / 3600.0, "repeats": todo, "basis": "this variant's CPU per run"}
    model = _modelled_run_s(results, name, variant)
    if model is None:
        return None
    run_s, factor = model
    out = {"cpu_h": todo * run_s / 3600.0, "repeats": todo, "factor": factor,
           "basis": "the paper runs' wall per run x training work (weights x buffer rows) against theirs"}
    ratios = []
    for other in results:
        cpu, other_model = _measured_cpu_s(results, other, variant), _modelled_run_s(results, other, variant)
        if other != name and cpu is not None and other_model is not None:
            ratios.append(cpu / other_model[0])
    if ratios:
        out["calibration"] = float(np.mean(ratios))
        out["cpu_h"] *= out["calibration"]
        out["basis"] += ", corrected by the variant's measured CPU over that model on other configs"
    return out


def _estimate_text(results: dict[str, Any], name: str, variant: str) -> str:
    est = cpu_estimate(results, name, variant)
    return "" if est is None else f"; {est['repeats']} more: about {est['cpu_h']:.1f} CPU-h (estimate)"


def _entry_status(r: dict[str, Any]) -> str:
    """How an entry's repeats came about: measured (and its CPU-hours where recorded) or derived."""
    if r.get("derived"):
        return f"{r['n_repeats']} repeats, {r['derived']}"
    cpu = "" if r.get("cpu_h") is None else f", {r['cpu_h']:.2f} CPU-h"
    started = {p["repeat"]: p for p in r.get("in_progress") or [] if p.get("rmse_n")}  # no iteration yet: not run
    missing = [k for k in r.get("missing_repeats") or [] if k not in started]
    text = f"{r['n_repeats']} repeats{cpu}"
    if started:
        text += "; unfinished: " + "; ".join(
            f"repeat {k} at iteration {p['iterations']}, best {p['best_rmse_n']:.2f} N at iteration "
            f"{p['best_iteration']} (iteration 1: {p['rmse_n'][0]:.2f} N)" for k, p in sorted(started.items()))
    if missing:
        text += f" (repeats {', '.join(map(str, missing))} not yet run)"
    return text


def ladder_table(results: dict[str, Any]) -> list[str]:
    """The size ladder (:data:`SIZE_LADDER`) per config: size, best iteration, later/first ratio and the rank
    test per rung, or how far its runs got."""
    rows = ["| size ladder (issue 30) | rung | inputs – hidden – buffer | repeats | best iteration | later / it. 1 "
            "(95 % CI) | rank test p: better | status |", "|---|---|---|---|---|---|---|---|"]
    for name in LADDER_CONFIGS:
        for variant, label in SIZE_LADDER:
            r = results.get(name, {}).get(variant) or {}
            st = r.get("statistics") or {}
            if not r.get("n_repeats") or "later_first_ratio" not in st:
                status = _entry_status(r) if r.get("in_progress") else "not run"
                rows.append(f"| {name} | {label} (`{variant}`) | – | 0 | – | – | – | {status}"
                            f"{_estimate_text(results, name, variant)} |")
                continue
            z = r.get("size") or {}
            size = f"{z['n_inputs']} – {z['hidden']} – {z['buffer_size']}" if z else "–"
            ratio = st["later_first_ratio"]
            rows.append(f"| {name} | {label} (`{variant}`) | {size} | {r['n_repeats']} | {_ms(r['best_iteration'])} | "
                        f"{ratio['geometric_mean']:.2f} ({ratio['ci_95_bca'][0]:.2f}–{ratio['ci_95_bca'][1]:.2f}) | "
                        f"{_p(st['rank_test']['p_better'])} | {_entry_status(r)}{_estimate_text(results, name, variant)} |")
    return rows


def _latest_results(path: Path, results: dict[str, Any]) -> dict[str, Any]:
    """``results`` updated with the entries a concurrent run of this script wrote to ``path`` meanwhile."""
    import json

    try:
        stored = json.loads(path.read_text()).get("results", {})
    except (OSError, ValueError, AttributeError):
        return results
    merged = {name: dict(entries) for name, entries in stored.items()}
    for name, entries in results.items():
        for variant, res in entries.items():
            merged.setdefault(name, {}).setdefault(variant, res)
    return merged


def _doc_header(doc: dict[str, Any]) -> None:
    """The entries' shared parts: generator, definitions, the paper's numbers and the i.i.d. references."""
    doc.update({"generator": GENERATOR, "definitions": DEFINITIONS,
                "paper_semantics": paper_semantics(), "pinned": list(PINNED),
                "paper": {"source": "Pelaez-Rodriguez et al. 2024, Table 5 (RMSE, OPR, best iteration; means of "
                                    f"{PAPER_REPEATS} repeats) and Table 7 (slopes)",
                          "rows": {f"exp{e:02d}": paper_row(e) for e in PAPER_ROWS}, "means": PAPER_MEANS,
                          "against_iid": paper_vs_iid(),
                          "against_iid_cumulative": paper_vs_iid(counter="cumulative")},
                "iid_best_iteration": {c: iid_summary(7, 100, c) for c in ("reset", "cumulative")},
                "open_readings": {v: {"overrides": VARIANTS[v], "configs": list(c)} for v, c in OPEN_READINGS.items()}})
    doc.pop("iid_best_iteration_mean", None)  # superseded by iid_best_iteration


def ladder_figure(doc: dict[str, Any], path: Path) -> Path:
    """``--figure``: per ladder config, the best iteration (mean +- SD over repeats) and the later/first ratio
    (geometric mean, BCa 95 % CI) against the rung's size, the paper's best iteration and the i.i.d. values
    beside them; rungs not run yet are left empty. Refuses to replace a PNG this project did not write."""
    from matplotlib.figure import Figure

    from shaker_env.io import atomic_write_png, is_own_png

    if path.exists() and not is_own_png(path):
        raise ValueError(f"--figure {path}: a file this project did not write; refusing to overwrite")
    results = doc.get("results", {})
    iid = iid_summary(7, 100)["mean"]
    fig = Figure(figsize=(10, 3.2 * len(LADDER_CONFIGS)), layout="constrained")
    axes = fig.subplots(len(LADDER_CONFIGS), 2, squeeze=False)
    for row, name in zip(axes, LADDER_CONFIGS):
        labels, its, ratios = [], [], []
        for i, (variant, _) in enumerate(SIZE_LADDER):
            r = results.get(name, {}).get(variant) or {}
            z, st = r.get("size") or {}, r.get("statistics") or {}
            labels.append(f"{variant}\n{z['n_inputs']}-{z['hidden']}, k {z['buffer_size']}" if z else variant)
            if r.get("n_repeats") and "later_first_ratio" in st:
                its.append((i, r["best_iteration"]["mean"], r["best_iteration"]["std"], r["n_repeats"]))
                lf = st["later_first_ratio"]
                ratios.append((i, lf["geometric_mean"], *lf["ci_95_bca"]))
        x = np.arange(len(labels))
        ax = row[0]
        if its:
            i, m, sd, n = (np.array(v) for v in zip(*its))
            ax.errorbar(i, m, yerr=sd, fmt="o", capsize=4, label="ours: mean ± SD")
            for xi, mi, ni in zip(i, m, n):
                ax.annotate(f"n={int(ni)}", (xi, mi), textcoords="offset points", xytext=(6, 4), fontsize=7)
        exp = _exp_number(name)
        if exp is not None:
            ax.axhline(PAPER_ROWS[exp][2], color="C3", ls="--", label=f"paper, Table 5 Exp {exp}")
        ax.axhline(iid, color="0.5", ls=":", label="i.i.d. iterations")
        ax.set(title=f"{name}: best iteration", ylabel="iteration", xticks=x, xlim=(-0.5, x[-1] + 0.5))
        ax.set_xticklabels(labels, fontsize=7)
        ax.legend(fontsize=7)
        ax = row[1]
        if ratios:
            i, g, lo, hi = (np.array(v) for v in zip(*ratios))
            ax.errorbar(i, g, yerr=[g - lo, hi - g], fmt="o", capsize=4, label="ours: geometric mean, 95 % CI")
        ax.axhline(1.0, color="0.5", ls=":", label="no change")
        ax.set(title=f"{name}: later / first iteration RMSE", ylabel="ratio", xticks=x, xlim=(-0.5, x[-1] + 0.5))
        ax.set_xticklabels(labels, fontsize=7)
        ax.legend(fontsize=7)
    return atomic_write_png(path, fig)


def ladder_record(results: dict[str, Any]) -> dict[str, Any]:
    """The JSON's ``size_ladder``: its rungs and how ``buffer_paper_iters``'
    buffer follows from each config's ``paper`` runs (:func:`buffer_for_paper_iterations`)."""
    buffers = {}
    for name in BUFFER_PAPER_ITERS:
        entry, exp = results.get(name, {}).get("paper"), _exp_number(name)
        if not entry or not entry.get("n_repeats") or exp is None:
            continue
        path = Path(entry["config"])
        n = load_config(path if path.is_absolute() else _ROOT / path).build_reference().force_n.size
        buffers[name] = {**buffer_for_paper_iterations(entry, PAPER_ROWS[exp][1], n),
                         "our_buffer_size": (entry.get("size") or entry_size(entry))["buffer_size"], "used": BUFFER_PAPER_ITERS[name]}
    return {"rungs": [{"variant": v, "label": label, "overrides": VARIANTS[v] if v != "buffer_paper_iters"
                       else {c: config_variant(v, c) for c in BUFFER_PAPER_ITERS}} for v, label in SIZE_LADDER],
            "configs": list(LADDER_CONFIGS), "buffer_paper_iters": buffers,
            "buffer_rule": "ilc.buffer_size = k * (our mean OPR over the paper runs' iterations) / (Table 5's OPR), "
                           "to the hundred: a buffer that holds as many of our iterations as k = 50 000 holds of "
                           "the paper's (an iteration appends OPR x N points; N the same for both)"}


def recompute(out: Path) -> int:
    """Every entry's ``statistics`` again from its repeats' recorded RMSEs (the circular ``null`` of
    before issue 30 is dropped); entries without a ``machine`` say the runs did not record one."""

    if not out.is_file():
        raise ValueError(f"--out {out}: no such file to recompute")
    doc = read_own_json(out)
    _doc_header(doc)
    for name, entries in doc.get("results", {}).items():
        for variant, res in entries.items():
            if res.get("derived"):
                continue  # made again below from its source entry
            res.pop("null", None)
            res.setdefault("machine", None)
            if res["machine"] is None:
                res["machine_note"] = "not recorded (the runs predate issue 30)"
            res.setdefault("stop_rule", {}).setdefault("unimproved_counter", "reset")
            if res.get("repeats") and "size" not in res:
                res["size"] = entry_size(res)
            if res.get("n_repeats"):
                ok = [rec for rec in res["repeats"] if "rmse_n" in rec]
                for rec in ok:
                    rec.update(run_statistics(rec["rmse_n"]))
                res.update(summarise(ok))
                res["statistics"] = entry_statistics(res)
                print(f"{name}/{variant}: recomputed from {res['statistics']['n_runs']} repeats", flush=True)
    add_derived(doc.get("results", {}))
    doc["size_ladder"] = ladder_record(doc.get("results", {}))
    doc["statistics_machine"] = machine()
    atomic_write_json(out, doc)
    return 0


def read_own_json(path: Path, generator: str = GENERATOR) -> dict[str, Any]:
    """``path`` as ``generator`` wrote it (``{}`` where there is none yet), checked before any run: a folder, a
    file that is not JSON, or one another program wrote is refused, never overwritten."""
    import json

    if path.is_dir():
        raise ValueError(f"--out {path}: a folder; expected the JSON file to write")
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # UnicodeDecodeError is a ValueError
        raise ValueError(f"{path}: not a JSON file of this script ({exc}); refusing to overwrite") from None
    if not isinstance(doc, dict) or doc.get("generator") != generator:
        raise ValueError(f"{path}: not written by {generator}; refusing to overwrite")
    return doc


def parse_names(text: str, known: Sequence[str], flag: str) -> list[str]:
    """A comma list of names, each one of ``known``."""
    names = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [v for v in names if v not in known]
    if unknown:
        raise ValueError(f"{flag}: unknown {', '.join(unknown)}; expected some of {', '.join(known)}")
    return names


def parse_range(text: str | None, flag: str) -> range | None:
    """``A:B`` as ``range(A, B)`` (``None``: all)."""
    if text is None:
        return None
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"{flag}: expected A:B (integers), got {text!r}") from None
    return range(a, b)


def config_paths(text: str) -> list[str]:
    """A comma list of :data:`CONFIGS` names or config paths, as paths."""
    return [CONFIGS.get(c.strip(), c.strip()) for c in text.split(",") if c.strip()]


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    p = argparse.ArgumentParser(prog=GENERATOR, description=__doc__.splitlines()[0])
    p.add_argument("--configs", default="ci,exp13,exp11,exp06",
                   help=f"comma list among {','.join(CONFIGS)} or config paths (default: %(default)s)")
    p.add_argument("--variants", default="paper", help=f"comma list among {','.join(VARIANTS)} (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=10, help="repeats per config and variant (default: %(default)s)")
    p.add_argument("--epochs", type=int, default=10000, help="epoch cap (Table 2: 10000; default: %(default)s)")
    p.add_argument("--out", type=Path, default=Path("results/paper_protocol_stats.json"))
    p.add_argument("--runs", type=Path, default=Path("runs/paper_protocol_stats"), help="run directories")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="one more override for every run (after the variant's); repeatable")
    p.add_argument("--run-repeats", default=None, metavar="A:B",
                   help="run only repeats A..B-1 (others are read where finished; default: all)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--table", action="store_true", help="print docs/ilc.md's section from --out and run nothing")
    p.add_argument("--figure", type=Path, default=None, metavar="PNG",
                   help="draw the size ladder (results/paper_protocol_stats_size_ladder.png) from --out and run nothing")
    p.add_argument("--recompute", action="store_true",
                   help="recompute every entry's statistics in --out from its recorded per-iteration RMSEs; run nothing")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the statistics; merge them into ``--out`` (entries of other configs and variants are kept)."""
    args = build_parser().parse_args(argv)

    def _main() -> int:
        if args.table:
            import json

            print(markdown_table(json.loads(args.out.read_text())))
            return 0
        if args.recompute:
            return recompute(args.out)
        if args.figure is not None:
            import json

            print(ladder_figure(json.loads(args.out.read_text()), args.figure))
            return 0
        if args.repeats < 1 or args.epochs < 1:
            raise ValueError("--repeats and --epochs: expected >= 1")
        variants = parse_names(args.variants, VARIANTS, "--variants")
        run_repeats = parse_range(args.run_repeats, "--run-repeats")
        configs = config_paths(args.configs)
        for c in configs:  # bad input: before any run
            for v in variants:
                load_config(c, variant_overrides(v, args.epochs, args.overrides, load_config(c).name))
        doc = read_own_json(args.out)
        _doc_header(doc)
        doc.setdefault("results", {})
        for c in configs:
            name = load_config(c).name
            for v in variants:
                res = run_variant(c, v, args.repeats, args.epochs, args.runs, args.overrides,
                                  progress=not args.quiet, run_repeats=run_repeats)
                if not res["repeats"] and not res["in_progress"]:  # none finished or started (e.g. 0:0 elsewhere)
                    print(f"{name}/{v}: no finished repeat in {args.runs}; its entry in {args.out} is kept as it was",
                          flush=True)
                    continue
                doc["results"] = _latest_results(args.out, doc["results"])  # another process may have added some
                if not res["repeats"] and ((doc["results"].get(name) or {}).get(v) or {}).get("n_repeats"):
                    print(f"{name}/{v}: no finished repeat in {args.runs}; its entry in {args.out} is kept as it was",
                          flush=True)  # finished repeats are never replaced by none
                    continue
                doc["results"].setdefault(name, {})[v] = res
                add_derived(doc["results"])
                doc["size_ladder"] = ladder_record(doc["results"])
                atomic_write_json(args.out, doc)
                best, it = res["best_rmse_n"], res["best_iteration"]
                if not res["repeats"]:
                    print(f"{name}/{v}: under way, {_entry_status(res)}", flush=True)
                    continue
                if not res["n_repeats"]:
                    print(f"{name}/{v}: every repeat failed: {res['repeats'][0].get('error')}", flush=True)
                    continue
                print(f"{name}/{v} ({res['n_repeats']} repeats, epochs <= {args.epochs}): best "
                      f"{best['mean']:.2f} +- {best['std']:.2f} N at iteration {it['mean']:.2f} +- {it['std']:.2f}; "
                      f"later/first {res['statistics']['later_first_ratio']['geometric_mean']:.2f}",
                      flush=True)
        return 0

    return run_cli(_main)


if __name__ == "__main__":
    raise SystemExit(main())
