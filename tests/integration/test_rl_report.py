"""Seed-aware RL statistics (scripts/rl_report.py) and the resumable seed runner (scripts/rl_seeds.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import trim_mean

from tests.conftest import load_script

report = load_script("rl_report")


def _scores(seed_offsets, n_refs: int, noise: float = 0.1, seed: int = 0) -> np.ndarray:
    """``X[seed, reference]``: a reference difficulty shared by every seed, each seed's offset, noise."""
    rng = np.random.default_rng(seed)
    difficulty = rng.uniform(0.2, 0.9, n_refs)
    offsets = np.asarray(seed_offsets, dtype=float)[:, None]
    return difficulty[None, :] + offsets + noise * rng.standard_normal((len(offsets), n_refs))


def _direct_crossed(x: np.ndarray, func, reps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    s, r = x.shape
    return np.array([func(x[np.ix_(rng.integers(0, s, s), rng.integers(0, r, r))]) for _ in range(reps)])


def _agree_within_mc(ci, boot: np.ndarray, reps: int) -> None:
    """Two percentile intervals of one bootstrap agree to Monte-Carlo error (~0.07 sd at 2000 draws; 4 sigma)."""
    sd = boot.std()
    lo, hi = np.quantile(boot, [0.025, 0.975])
    tol = 4 * 0.06 * sd * np.sqrt(2000 / reps) * np.sqrt(1.5)
    assert ci[0] == pytest.approx(lo, abs=tol) and ci[1] == pytest.approx(hi, abs=tol)


@pytest.mark.parametrize("statistic,func", [("mean", np.mean), ("iqm", lambda m: trim_mean(m, 0.25, axis=None))])
def test_the_seeds_x_refs_bootstrap_is_a_direct_numpy_bootstrap(statistic, func) -> None:
    x = _scores([-0.08, 0.0, 0.05, 0.1], 60)
    point, ci, boot = report.crossed_bootstrap(x, statistic, reps=4000, seed=1)
    assert point == pytest.approx(func(x), rel=1e-12)
    direct = _direct_crossed(x, func, 2000, seed=7)
    assert boot.std() == pytest.approx(direct.std(), rel=0.12)
    _agree_within_mc(ci, direct, 2000)


def test_the_stratified_bootstrap_resamples_the_seeds_per_reference_as_rliable() -> None:
    x = _scores([-0.08, 0.0, 0.05], 50)
    point, ci = report.stratified_bootstrap(x, np.mean, reps=3000, seed=2)
    rng = np.random.default_rng(9)
    s, r = x.shape
    direct = np.array([np.mean([x[rng.integers(0, s, s), j] for j in range(r)]) for _ in range(2000)])
    assert point[0] == pytest.approx(x.mean())
    _agree_within_mc(ci[:, 0], direct, 2000)


def test_the_stratified_bootstrap_agrees_with_rliables_where_rliable_imports() -> None:
    try:
        from rliable import library, metrics
    except Exception as exc:  # noqa: BLE001  (rliable 1.2 needs arch < 8 and pandas < 3)
        pytest.skip(f"rliable.library does not import here ({type(exc).__name__}); needs arch < 8 with pandas < 3")
    x = _scores([-0.08, 0.0, 0.05], 50)
    np.random.seed(3)
    _, cis = library.get_interval_estimates({"x": x}, lambda m: np.array([metrics.aggregate_iqm(m)]), reps=3000)
    _, ci = report.stratified_bootstrap(x, metrics.aggregate_iqm, reps=3000, seed=3)
    width = cis["x"][1, 0] - cis["x"][0, 0]
    assert ci[:, 0] == pytest.approx(cis["x"][:, 0], abs=0.15 * width)


def test_a_seed_offset_widens_the_seeds_x_refs_interval_but_not_rliables() -> None:
    offsets = np.array([-0.1, -0.03, 0.0, 0.04, 0.1])
    x = _scores(offsets, 400, noise=0.02)
    _, crossed, _ = report.crossed_bootstrap(x, "mean", reps=4000)
    _, strat = report.stratified_bootstrap(x, np.mean, reps=1000)
    seed_means = x.mean(axis=1)
    # the bootstrap sd of a mean of 5 resampled seeds is sd(seed means) * sqrt((S - 1) / S) / sqrt(S)
    expected = 2 * 1.96 * seed_means.std(ddof=0) / np.sqrt(len(offsets))
    assert crossed[1] - crossed[0] == pytest.approx(expected, rel=0.25)
    assert crossed[1] - crossed[0] > 4 * (strat[1, 0] - strat[0, 0])
    lo, hi = report.seed_t_interval(seed_means)
    assert lo < crossed[0] < crossed[1] < hi  # 5 seeds: the t-interval is the wider


def test_probability_of_improvement_is_rliables_and_its_interval_brackets_it() -> None:
    from rliable import metrics  # rliable.metrics needs numpy and scipy only

    rng = np.random.default_rng(4)
    x = np.round(rng.uniform(0, 1, (3, 40)), 1)  # rounded: ties count one half
    y = np.round(rng.uniform(0, 1, (4, 40)) - 0.1, 1)
    p, (lo, hi) = report.probability_of_improvement(x, y, reps=2000)
    assert p == pytest.approx(metrics.probability_of_improvement(x, y), abs=1e-12)
    assert lo < p < hi
    assert report.probability_of_improvement(y + 5.0, y, reps=200)[0] == 1.0
    assert report.probability_of_improvement(y, y, reps=200)[0] == pytest.approx(0.5)


def test_a_row_with_one_seed_is_refused_in_one_line_and_flagged(tmp_path) -> None:
    x = _scores([0.0], 20)
    with pytest.raises(report.ReportInputError, match=r"^row ppo: 1 seed; an interval over seeds needs >= 2 seeds$"):
        report.row_statistics("ppo", x)
    runs = [{"method": "ppo", "seed": 0, "split": "test", "scores": list(x[0])}]
    runs += [{"method": "sac", "seed": k, "split": "test", "scores": list(v)} for k, v in enumerate(_scores([0, .1], 20))]
    rep = report.report({"env_id": "E", "runs": runs}, reps=200, profile_reps=20)
    assert list(rep["flagged"]) == ["ppo"] and "mean_ci95" not in rep["rows"]["ppo"]
    assert rep["rows"]["sac"]["mean_ci95"][0] < rep["rows"]["sac"]["mean"] < rep["rows"]["sac"]["mean_ci95"][1]
    summary = load_script("rl_baselines").summarise({"curves": [], "runs": [
        {**runs[0], "mean_score": float(x.mean()), "per_kind": {"walking": 0.5}}]})
    assert summary["ppo"]["ci95"] is None and summary["ppo"]["seed_interval"].startswith("row ppo: 1 seed")


def test_the_report_cli_writes_its_files_and_names_a_bad_input(tmp_path) -> None:
    x = _scores([0.0, 0.05, -0.05], 30)
    y = _scores([0.1, 0.2], 30, seed=1)
    runs = [{"method": "a", "seed": k, "split": "test", "scores": list(v)} for k, v in enumerate(x)]
    runs += [{"method": "b", "seed": k, "split": "test", "scores": list(v)} for k, v in enumerate(y)]
    runs.append({"method": "zero", "seed": None, "split": "test", "scores": [0.0] * 30})
    src = tmp_path / "runs.json"
    src.write_text(json.dumps({"env_id": "E", "runs": runs}))
    out = tmp_path / "rep"
    assert report.main(["--from-json", str(src), "--out", str(out), "--reps", "300", "--profile-reps", "30"]) == 0
    rep = json.loads(out.with_suffix(".json").read_text())
    assert rep["rows"]["a"]["seed_means"] == pytest.approx(list(x.mean(axis=1)))
    assert rep["probability_of_improvement"]["b"]["a"]["p"] > 0.5 and "zero" not in rep["probability_of_improvement"]
    profile = rep["profiles"]["rows"]["a"]["fraction_above"]
    assert profile[0] == pytest.approx(np.mean(x > 0.0)) and all(np.diff(profile) <= 0)
    assert (tmp_path / "rep_profiles.png").stat().st_size > 0 and (tmp_path / "rep_poi.png").stat().st_size > 0
    assert "| a | 3 |" in out.with_suffix(".md").read_text()
    runs[1]["scores"] = runs[1]["scores"][:10]
    src.write_text(json.dumps({"env_id": "E", "runs": runs}))
    assert report.main(["--from-json", str(src), "--out", str(out)]) == 2
    (tmp_path / "bad.json").write_text("{")
    assert report.main(["--from-json", str(tmp_path / "bad.json"), "--out", str(out)]) == 2


def test_the_seed_runner_reuses_finished_seeds_and_runs_only_the_missing_ones(tmp_path, capsys) -> None:
    seeds = load_script("rl_seeds")
    assert seeds.parse_seeds("0-2,5") == [0, 1, 2, 5]
    for bad in ("a", "3-x", "-1", ""):
        with pytest.raises(ValueError, match="--seeds"):
            seeds.parse_seeds(bad)
    doc = {"runs": [{"method": "ppo_lowstd", "seed": 1, "split": "test"}, {"method": "ppo", "seed": 2, "split": "test"}]}
    (tmp_path / "rl_runs_x.json").write_text(json.dumps(doc))
    (tmp_path / "rl_runs_broken.json").write_text("{")
    assert seeds.finished("ppo_lowstd", tmp_path) == {1: str(tmp_path / "rl_runs_x.json")}
    assert seeds.main(["--row", "ppo_lowstd", "--seeds", "1-2", "--results", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "seed 1: finished in" in out and "seed 2: would run" in out and "--tag ppo_lowstd --eval-every 20480 --seeds 2" in out
    with pytest.raises(SystemExit):
        seeds.main(["--row", "nope", "--dry-run"])


def test_the_references_bootstrap_of_one_agent_is_a_direct_one() -> None:
    x = _scores([0.0], 80)[0]
    point, ci = report.references_bootstrap(x, "mean", reps=4000, seed=3)
    rng = np.random.default_rng(5)
    direct = np.array([x[rng.integers(0, x.size, x.size)].mean() for _ in range(2000)])
    assert point == pytest.approx(x.mean(), rel=1e-12)
    _agree_within_mc(ci, direct, 2000)
    assert report.references_bootstrap(x, "iqm", reps=500)[0] == pytest.approx(trim_mean(x, 0.25))
    with pytest.raises(report.ReportInputError, match="references_bootstrap"):
        report.references_bootstrap(x[:1], "mean")


def test_the_agents_eval_tables_pair_each_row_with_the_same_agents_baseline(tmp_path) -> None:
    test = _scores([0.0, 0.1], 40)
    plant = test - 0.2
    runs = [{"method": "a", "seed": s, "env_id": "E-v1", "split": split, "mean_score": float(v.mean()), "scores": list(v)}
            for split, m in (("test", test), ("test_plant", plant)) for s, v in zip((3, 4), m)]
    runs.append({"method": "b", "seed": 1, "env_id": "E-v1", "split": "test_plant", "mean_score": float(plant[0].mean()),
                 "scores": list(plant[0])})
    tables = report.agents_eval_tables({"runs": runs}, reps=500, baseline=("E-v1", "test"))
    a, b = tables["E-v1 test_plant"]["a"], tables["E-v1 test_plant"]["b"]
    assert a["interval"] == "seeds x refs" and a["seed_ids"] == [3, 4]
    assert a["baseline_mean"] == pytest.approx(test.mean()) and a["mean"] == pytest.approx(plant.mean())
    assert b["interval"] == "references only (1 seed)" and "baseline_mean" not in b  # seed 1 has no test run
    assert b["mean_ci95"][0] < b["mean"] < b["mean_ci95"][1]
    assert "baseline_mean" not in tables["E-v1 test"]["a"]
    # by default a row is read against its own training id's test split: an agent trained on -v2 against -v2's
    v2 = [{"method": "c", "seed": s, "env_id": env, "split": "test", "train_env": "E-v2", "mean_score": float(v.mean()),
           "scores": list(v)} for env, m in (("E-v2", test), ("E-v1", plant)) for s, v in zip((3, 4), m)]
    c = report.agents_eval_tables({"runs": v2}, reps=200)["E-v1 test"]["c"]
    assert c["baseline"] == "E-v2 test" and c["baseline_mean"] == pytest.approx(test.mean())
    runs[1]["scores"] = runs[1]["scores"][:10]
    with pytest.raises(report.ReportInputError, match="^E-v1 test: row a: its seeds were scored on different"):
        report.agents_eval_tables({"runs": runs}, reps=50)


def test_no_two_committed_leaderboard_rows_are_one_agent() -> None:
    """A row whose per-reference test scores are another row's (as 'PPO from BC', whose kept checkpoint was BC's
    step 0) reports one agent twice."""
    doc = json.loads((Path(__file__).resolve().parents[2] / "results" / "rl_leaderboard.json").read_text())
    matrices = {k: v for k, v in report.score_matrices(doc).items() if k not in report.DETERMINISTIC}
    names = list(matrices)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            same_shape = matrices[a].shape == matrices[b].shape
            assert not (same_shape and np.array_equal(matrices[a], matrices[b])), (a, b)


def test_the_report_cli_adds_a_table_per_id_and_split_of_the_agents_eval_files(tmp_path) -> None:
    x = _scores([0.0, 0.05], 30)
    src = tmp_path / "runs.json"
    src.write_text(json.dumps({"env_id": "E", "runs": [
        {"method": "a", "seed": k, "split": "test", "scores": list(v)} for k, v in enumerate(x)]}))
    plant, v2 = tmp_path / "plant.json", tmp_path / "v2.json"
    plant.write_text(json.dumps({"runs": [
        {"method": "a", "seed": k, "env_id": "E-v1", "split": "test_plant", "mean_score": float(v.mean()),
         "scores": list(v - 0.1)} for k, v in enumerate(x)]}))
    v2.write_text(json.dumps({"runs": [{"method": "a", "seed": 0, "env_id": "E-v2", "split": "test",
                                        "mean_score": 0.3, "scores": list(x[0] - 0.3)}]}))
    out = tmp_path / "rep"
    args = ["--from-json", str(src), "--out", str(out), "--reps", "200", "--profile-reps", "20"]
    assert report.main([*args, "--agents-eval", f"{plant},{v2}"]) == 0
    md = out.with_suffix(".md").read_text()
    assert "## E-v1 test_plant" in md and "## E-v2 test" in md and "references only (1 seed)" in md
    rep = json.loads(out.with_suffix(".json").read_text())
    assert rep["agents_eval"]["E-v1 test_plant"]["a"]["mean"] == pytest.approx(x.mean() - 0.1)
    (tmp_path / "bad.json").write_text(json.dumps({"nothing": 1}))
    assert report.main([*args, "--agents-eval", str(tmp_path / "bad.json")]) == 2
