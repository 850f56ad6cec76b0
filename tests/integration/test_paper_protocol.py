"""The paper's protocol like with like (issue 21): the clipped assessment, both slope definitions, the null
model, a fresh network per iteration, the past-voltage diagnostic and the statistics script's repeats."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import load_script

from ilc_trainer import algorithm
from ilc_trainer.network import InverseMLP, reinitialise_
from shaker_env.limits import make_safe
from shaker_env.metrics import rmse
from shaker_env.observation import ObservationSpec
from shaker_run.config import load_config
from shaker_run.figures import convergence_slopes

ROOT = Path(__file__).resolve().parents[2]
CI = ROOT / "configs" / "ci.yaml"
#: ci.yaml as the paper's loop, tiny training
PAPER_LOOP = ["ilc.refine_steps=0", "ilc.offset_mode=random", "ilc.keep_initial=false", "ilc.min_improvement=0",
              "ilc.train.epochs=3", "ilc.threads=1", "output.rerun=off", "limits.max_slew_v_per_s=null"]


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def _stats_script():
    return load_script("paper_protocol_stats", "paper_protocol_stats")


# -- 1. the clipped assessment -------------------------------------------------------------------------
def _constructed_run(assessment: str, monkeypatch: pytest.MonkeyPatch, extra: tuple = (), seen: list | None = None) -> tuple:
    """One iteration whose network drive is replaced by a sine of 1.5 v_max: it has to be clipped and it
    does not end at rest (make_safe's brake changes its last samples). The tolerance
    is so wide that every sample is appended, so the buffer shows exactly which drive was appended."""
    cfg = load_config(CI, [*PAPER_LOOP, f"ilc.assessment={assessment}", "ilc.max_iterations=1",
                           "tolerance_n=1000000", *extra])
    ref = cfg.build_reference()
    n = ref.force_n.size
    v_max = algorithm.effective_v_max(cfg)
    raw = 1.5 * v_max * np.sin(2 * np.pi * 0.4 * np.arange(n) / ref.fs_hz + 0.3)

    def fake_rollout(net, spec, model, reference_n, offsets_n, **kwargs):
        p = np.atleast_1d(offsets_n).size
        if seen is not None:
            seen.append(kwargs)
        return algorithm.Rollout(np.atleast_1d(offsets_n), np.tile(raw, (p, 1)), np.zeros((p, n)), np.zeros((p, n)))

    monkeypatch.setattr(algorithm, "rollout", fake_rollout)
    snaps = []
    result = algorithm.run(cfg, on_iteration=lambda s: snaps.append(s.buffer.appended_v[-n:].copy()), reference=ref)
    return cfg, ref, raw, v_max, result, snaps[0]


def test_clipped_assessment_appends_the_unbraked_clipped_drive(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg, ref, raw, v_max, result, appended = _constructed_run("clipped", monkeypatch)
    clipped = np.clip(raw, -v_max, v_max)
    linear = cfg.build_model().linear_twin()
    safe = make_safe(linear, clipped, v_max, brake_samples=algorithm.brake_window(ref.pad_samples, raw.size, ref.fs_hz))
    # the constructed case: the brake does change the samples
    assert np.max(np.abs(safe.drive_v - clipped)) > 0.1
    np.testing.assert_array_equal(appended, clipped)  # as generated, clipped to +-v_max, nothing else
    hist = result.history[0]
    offset = hist["offset_n"]
    assert hist["rmse_n"] == pytest.approx(rmse(ref.force_n + offset, linear.simulate(clipped).force_n), rel=1e-9)
    assert hist["safe_rmse_n"] == pytest.approx(rmse(ref.force_n + offset, safe.sim.force_n), rel=1e-9)
    # what the run hands out is the made-safe best drive, within voltage and stroke; both RMSEs side by side
    np.testing.assert_allclose(result.drive_v, safe.drive_v, atol=1e-9)
    assert np.max(np.abs(result.drive_v)) <= v_max + 1e-12
    assert np.max(np.abs(linear.simulate(result.drive_v).displacement_m)) <= cfg.shaker_params().stroke_m
    assert result.extra["assessed_rmse_n"] == pytest.approx(hist["rmse_n"], rel=1e-12)
    assert result.extra["handed_out_rmse_n"] == pytest.approx(hist["safe_rmse_n"], rel=1e-9)
    assert result.extra["handed_out_rmse_n"] != pytest.approx(result.extra["assessed_rmse_n"], rel=1e-3)


def test_safe_assessment_appends_the_made_safe_drive(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg, ref, raw, v_max, result, appended = _constructed_run("safe", monkeypatch)
    linear = cfg.build_model().linear_twin()
    safe = make_safe(linear, raw, v_max, brake_samples=algorithm.brake_window(ref.pad_samples, raw.size, ref.fs_hz))
    np.testing.assert_allclose(appended, safe.drive_v, atol=1e-12)
    assert not np.allclose(appended, np.clip(raw, -v_max, v_max), atol=0.1)


def test_clipped_assessment_with_the_refinement_is_a_config_error() -> None:
    from shaker_run.config import ConfigError

    with pytest.raises(ConfigError, match="assessment clipped.*refine_steps 0"):
        load_config(CI, ["ilc.assessment=clipped", "ilc.refine_steps=5"])


# -- 3. both slopes and the null model -------------------------------------------------------------------
def test_both_slope_definitions_on_a_hand_computed_history() -> None:
    # RMSE 10, 12, 8, 9, 5, 7 at iterations 1..6: all six fit to -17.5 / 17.5 = -1 N/it; the improving
    # ones (1: 10, 3: 8, 5: 5) to -10 / 8 = -1.25 N/it
    hist = [{"iteration": i + 1, "rmse_n": r, "opr_pct": 50.0} for i, r in enumerate([10, 12, 8, 9, 5, 7])]
    slopes = convergence_slopes(hist)
    assert slopes["rmse_slope_n_per_it"] == pytest.approx(-1.0, abs=1e-12)
    assert slopes["rmse_slope_improving_n_per_it"] == pytest.approx(-1.25, abs=1e-12)
    assert slopes["opr_slope_pct_per_it"] == 0.0
    # a first iteration never beaten: one improving point, no improving slope
    assert convergence_slopes(hist[:2])["rmse_slope_improving_n_per_it"] is None


@pytest.mark.parametrize("counter, mean, sd", [("reset", 6.368, 4.67), ("cumulative", 5.23, 2.98)])
def test_iid_best_iteration_is_exact_for_both_counters(counter: str, mean: float, sd: float) -> None:
    """I.i.d. continuous RMSEs under the It-limit stop (7 unimproved, cap 100): the exact mean and SD of the
    best iteration (the issue's 6.368 / 4.67 and 5.23) agree with a Monte-Carlo of the loop's own stop
    rule within 4 of its standard errors, and with brute force over every ordering on a short cap."""
    stats = _stats_script()
    exact = stats.iid_summary(7, 100, counter)
    assert exact["mean"] == pytest.approx(mean, abs=0.005) and exact["sd"] == pytest.approx(sd, abs=0.005)
    assert stats.iid_best_iteration_pmf(7, 100, counter).sum() == pytest.approx(1.0, abs=1e-12)
    rng = np.random.default_rng(2)
    runs = 20_000
    draws = rng.random((runs, 100))
    best = np.array([int(np.argmin(x[:stats.stop_length(x, 7, 100, counter=counter)])) + 1 for x in draws])
    se = best.std(ddof=1) / np.sqrt(runs)
    assert abs(best.mean() - exact["mean"]) <= 4 * se
    assert abs(best.std(ddof=1) - exact["sd"]) <= 4 * exact["sd"] / np.sqrt(2 * runs) * 2  # SD's SE, heavy tail x2
    assert np.mean(best == 1) == pytest.approx(exact["p_best_at_1"], abs=4 * np.sqrt(0.125 * 0.875 / runs))
    from itertools import permutations

    perms = list(permutations(range(6)))
    brute = np.bincount([int(np.argmin(p[:stats.stop_length(np.array(p, float), 2, 6, counter=counter)]))
                         for p in perms], minlength=6) / len(perms)
    np.testing.assert_allclose(stats.iid_best_iteration_pmf(2, 6, counter), brute, atol=1e-12)


def test_the_counters_differ_where_an_improvement_comes_between_unimproved_iterations() -> None:
    stats = _stats_script()
    from ilc_trainer.checkpoint import unimproved_from_history

    r = np.array([10.0, 11.0, 9.0, 12.0, 13.0, 14.0])
    assert stats.stop_length(r, 2, 100, counter="reset") == 5
    assert stats.stop_length(r, 2, 100, counter="cumulative") == 4
    hist = [{"rmse_n": v} for v in r[:4]]
    assert unimproved_from_history(hist, 0.0, "reset") == 1
    assert unimproved_from_history(hist, 0.0, "cumulative") == 2


def test_order_tests_answer_which_way_the_iterations_move() -> None:
    """Later iterations 20 % better than the first: the rank test and the ratio say better; 20 % worse:
    worse; i.i.d. iterations: the rank test's p-values are uniform (its size is alpha)."""
    stats = _stats_script()
    rng = np.random.default_rng(4)
    noise = np.exp(0.05 * rng.standard_normal((10, 8)))
    for factor, side in ((0.8, "better"), (1.25, "worse")):
        runs = noise.copy()
        runs[:, 1:] *= factor
        out = stats.order_tests(list(runs), 8, rng, null_draws=20_000, bootstrap=2000)
        other = "worse" if side == "better" else "better"
        assert out["rank_test"][f"p_{side}"] < 1e-4 and out["rank_test"][f"p_{other}"] > 0.5
        assert out["later_first_ratio"][f"p_{side}"] < 1e-3
        lo, hi = out["later_first_ratio"]["ci_95_bca"]
        assert lo <= out["later_first_ratio"]["geometric_mean"] <= hi and (hi < 1.0 if side == "better" else lo > 1.0)
    # the later iterations that a longer run has (they exist because of the order) are not looked at
    longer = [list(x) + [0.001] * 5 for x in noise]
    assert stats.order_tests(longer, 8, rng, 1000, 200)["rank_test"]["sum"] == \
        stats.order_tests(list(noise), 8, rng, 1000, 200)["rank_test"]["sum"]
    # size: 4000 i.i.d. data sets of 10 repeats; P(p <= 0.05) is at most 0.05 (a discrete test) within 4 SE
    dist = stats.sum_pmf(np.full(8, 1 / 8), 10)
    x = rng.random((4000, 10, 8))
    sums = np.sum(x[:, :, 1:] < x[:, :, :1], axis=(1, 2))
    reject = np.mean([dist[s:].sum() <= 0.05 for s in sums])
    assert reject <= 0.05 + 4 * np.sqrt(0.05 * 0.95 / 4000) and reject > 0.02


def test_power_falls_with_the_references_noise() -> None:
    """The detectable later/first ratio is nearer 1 on a quiet reference than on a noisy one; the power
    curve rises as the ratio falls; at ratio 1 the power is the test's size."""
    stats = _stats_script()
    rng = np.random.default_rng(5)
    quiet = list(np.exp(0.02 * rng.standard_normal((10, 8))))
    noisy = list(np.exp(0.2 * rng.standard_normal((10, 8))))
    pq = stats.power(quiet, 8, np.random.default_rng(1), sims=1000)
    pn = stats.power(noisy, 8, np.random.default_rng(1), sims=1000)
    assert pq["log_rmse_sd"] < pn["log_rmse_sd"]
    assert pq["min_detectable_ratio"] is not None and pn["min_detectable_ratio"] is not None
    assert 1.0 > pq["min_detectable_ratio"] > pn["min_detectable_ratio"]
    curve = np.array(pn["curve"])
    assert curve[0, 1] <= 0.05 + 4 * np.sqrt(0.05 * 0.95 / 1000)
    assert np.all(np.diff(curve[:, 1]) >= -0.02)  # common random numbers: non-decreasing up to MC noise


def test_the_papers_tables_are_typed_as_their_mean_rows_say() -> None:
    stats = _stats_script()
    rows = np.array(list(stats.PAPER_ROWS.values()))
    assert sorted(stats.PAPER_ROWS) == list(range(1, 17))
    # Table 5 / 7 print their means to the shown digits: the typed rows must give them back
    for col, key, tol in ((0, "rmse_n", 0.005), (1, "opr_pct", 0.005), (2, "best_iteration", 0.005),
                          (3, "rmse_slope_n_per_it", 0.005)):
        assert rows[:, col].mean() == pytest.approx(stats.PAPER_MEANS[key], abs=tol + 1e-9), key
    pv = stats.paper_vs_iid()
    assert pv["p_high"] < 0.01 and len(pv["outside_band"]) == 9  # the reading of Table 5
    assert min(rows[:, 2]) == 1.4 and max(rows[:, 2]) == 18.2


def test_stop_length_is_the_loops_rule() -> None:
    stats = _stats_script()
    # improvements at 1, 2, 5; three unimproved after 5 stop before iteration 9
    r = np.array([9.0, 8.0, 8.5, 8.2, 7.0, 7.5, 7.1, 7.2, 1.0, 1.0])
    assert stats.stop_length(r, 3, 100) == 8
    assert stats.stop_length(r, 3, 6) == 6


# -- 4. a fresh network per iteration --------------------------------------------------------------------
def _entry_weights(overrides: list[str], monkeypatch: pytest.MonkeyPatch) -> tuple[list, list, object]:
    cfg = load_config(CI, [*PAPER_LOOP, "ilc.max_iterations=3", "ilc.max_unimproved=5",
                           "ilc.train.scaling=mapminmax", "ilc.train.init=nguyen_widrow", *overrides])
    real = algorithm.train_rprop
    before, after = [], []

    def spy(net, *args, **kwargs):
        before.append(copy.deepcopy(net.state_dict()))
        report = real(net, *args, **kwargs)
        after.append(copy.deepcopy(net.state_dict()))
        return report

    monkeypatch.setattr(algorithm, "train_rprop", spy)
    algorithm.run(cfg)
    return before, after, cfg


def test_warm_start_false_reinitialises_the_network_each_iteration(monkeypatch: pytest.MonkeyPatch) -> None:
    before, after, cfg = _entry_weights(["ilc.train.warm_start=false"], monkeypatch)
    assert len(before) == 3
    for it in (2, 3):
        entry, previous = before[it - 1], after[it - 2]
        fresh = InverseMLP(entry["hidden_layer.weight"].shape[1], cfg.ilc.hidden, 1.0, scaling="mapminmax")
        fresh.load_state_dict(previous)
        reinitialise_(fresh, "nguyen_widrow", algorithm.reinit_seed(cfg.seed, it))
        for key in ("hidden_layer.weight", "hidden_layer.bias", "output_layer.weight", "output_layer.bias"):
            torch.testing.assert_close(entry[key], fresh.state_dict()[key], rtol=0, atol=0)
            assert not torch.equal(entry[key], previous[key])  # not the last iteration's trained weights
        # mapminmax configured once, on the first iteration's data (Matlab's init keeps the ranges)
        for key in ("in_min", "in_gain", "out_min", "out_gain"):
            torch.testing.assert_close(entry[key], after[0][key], rtol=0, atol=0)
    assert not torch.equal(before[1]["hidden_layer.weight"], before[2]["hidden_layer.weight"])  # a new draw each time


def test_warm_start_true_continues_from_the_trained_weights(monkeypatch: pytest.MonkeyPatch) -> None:
    before, after, _ = _entry_weights([], monkeypatch)
    for it in (2, 3):
        for key, value in after[it - 2].items():
            torch.testing.assert_close(before[it - 1][key], value, rtol=0, atol=0)


# -- 5. the past-voltage diagnostic ----------------------------------------------------------------------
def test_past_voltage_false_zeroes_those_inputs_in_training_and_rollout() -> None:
    cfg = load_config(CI, PAPER_LOOP)
    spec = ObservationSpec(m=cfg.ilc.m, decimation=cfg.ilc.decimation, v_max=5.0)
    model = cfg.build_model()
    rng = np.random.default_rng(0)
    v = rng.uniform(-5, 5, 400)
    f = model.simulate(v).force_n
    x = spec.build(f, v, f, np.arange(v.size))
    algorithm.zero_past_voltage(x, spec)
    np.testing.assert_array_equal(x[:, spec.window:2 * spec.window], 0.0)  # the past-voltage block, by value:
    ref_block = spec.build(f, v, f, np.arange(v.size))
    np.testing.assert_array_equal(x[:, :spec.window], ref_block[:, :spec.window])
    np.testing.assert_array_equal(x[:, 2 * spec.window:], ref_block[:, 2 * spec.window:])
    # the rollout with the inputs zeroed equals that of a network blind to them
    torch.manual_seed(3)
    for scaling in ("fixed", "mapminmax"):
        net = InverseMLP(spec.size, 8, 5.0, scaling=scaling)
        if scaling == "mapminmax":
            net.configure(torch.as_tensor(x), torch.as_tensor(v / 5.0, dtype=torch.float32))
        blind = copy.deepcopy(net)
        with torch.no_grad():
            blind.hidden_layer.weight[:, spec.window:2 * spec.window] = 0.0
            if scaling == "mapminmax":  # zero raw input maps to (0 - in_min) * gain - 1: fold that shift out
                shift = (0.0 - blind.in_min) * blind.in_gain - 1.0
                blind.hidden_layer.bias += net.hidden_layer.weight[:, spec.window:2 * spec.window] @ \
                    shift[spec.window:2 * spec.window]
        ref = f[:300]
        a = algorithm.rollout(net, spec, model, ref, np.array([0.0, 2.0]), past_voltage=False)
        b = algorithm.rollout(blind, spec, model, ref, np.array([0.0, 2.0]))
        np.testing.assert_allclose(a.drive_v, b.drive_v, atol=2e-5)
        c = algorithm.rollout(net, spec, model, ref, np.array([0.0, 2.0]))
        assert not np.allclose(a.drive_v, c.drive_v, atol=1e-3)  # the inputs did matter


# -- the open readings as keys (issue 30, item 4) ---------------------------------------------------------
def test_rollout_clamp_false_leaves_the_rollouts_output_unbounded() -> None:
    """A network whose linear output is 3 (x v_max): clamped, the rollout drives +-v_max; unclamped it
    drives 3 v_max and the plant's response differs."""
    cfg = load_config(CI, PAPER_LOOP)
    spec = ObservationSpec(m=cfg.ilc.m, decimation=cfg.ilc.decimation, v_max=2.0)
    model = cfg.build_model()
    torch.manual_seed(0)
    net = InverseMLP(spec.size, 4, 2.0, scaling="fixed")
    with torch.no_grad():
        net.output_layer.weight.zero_()
        net.output_layer.bias.fill_(3.0)
    ref = np.zeros(200)
    on = algorithm.rollout(net, spec, model, ref, np.array([0.0]))
    off = algorithm.rollout(net, spec, model, ref, np.array([0.0]), clamp=False)
    np.testing.assert_allclose(on.drive_v, 2.0, rtol=1e-6)
    np.testing.assert_allclose(off.drive_v, 6.0, rtol=1e-6)
    assert not np.allclose(on.force_n, off.force_n)


def test_rollout_clamp_false_still_clips_what_is_assessed_and_handed_out(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list = []
    cfg, ref, raw, v_max, result, appended = _constructed_run("clipped", monkeypatch, ("ilc.rollout_clamp=false",), seen)
    assert seen and all(kw.get("clamp") is False for kw in seen)
    assert np.max(np.abs(appended)) <= v_max + 1e-12 and np.max(np.abs(result.drive_v)) <= v_max + 1e-12
    seen.clear()
    _constructed_run("clipped", monkeypatch, (), seen)
    assert all(kw.get("clamp") is True for kw in seen)


def test_error_reference_raw_scores_against_the_reference_itself(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg, ref, raw, v_max, result, _ = _constructed_run("clipped", monkeypatch, ("ilc.error_reference=raw",))
    linear = cfg.build_model().linear_twin()
    force = linear.simulate(np.clip(raw, -v_max, v_max)).force_n
    hist = result.history[0]
    assert abs(hist["offset_n"]) > 0.1  # a random offset was drawn and fed to the network
    assert hist["rmse_n"] == pytest.approx(rmse(ref.force_n, force), rel=1e-9)
    assert hist["rmse_n"] != pytest.approx(rmse(ref.force_n + hist["offset_n"], force), rel=1e-4)
    assert result.offset_n == 0.0 and result.extra["network_offset_n"] == hist["offset_n"]
    assert result.extra["handed_out_rmse_n"] == pytest.approx(rmse(ref.force_n, result.force_n), rel=1e-9)


@pytest.mark.parametrize("counter, stop", [("reset", 5), ("cumulative", 4)])
def test_unimproved_counter_decides_where_the_loop_stops(counter: str, stop: int,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """Scripted iteration RMSEs 10, 11, 9, 12, 13, 14 with 2 unimproved allowed: the reset counter stops
    after iteration 5, the cumulative one after iteration 4; both hand out iteration 3's drive."""
    scripted = iter([10.0, 11.0, 9.0, 12.0, 13.0, 14.0])
    real = algorithm.evaluate

    def evaluate(*args, **kwargs):
        return {**real(*args, **kwargs), "rmse_n": next(scripted)}

    monkeypatch.setattr(algorithm, "evaluate", evaluate)
    cfg = load_config(CI, [*PAPER_LOOP, "ilc.train.epochs=1", "ilc.max_iterations=10", "ilc.max_unimproved=2",
                           f"ilc.unimproved_counter={counter}"])
    result = algorithm.run(cfg)
    assert len(result.history) == stop and result.best_iteration == 3
    assert result.extra["stop_reason"] == "2 iterations without improvement"


def test_two_runs_with_one_seed_give_identical_rmses() -> None:
    """Within one machine the loop is bit-reproducible: the same config and seed twice, the same
    per-iteration RMSEs and drive to the last bit (across CPUs they may differ: the JSON names its machine)."""
    cfg = load_config(CI, [*PAPER_LOOP, "ilc.assessment=clipped", "ilc.max_iterations=2", "ilc.train.epochs=5"])
    a, b = algorithm.run(cfg), algorithm.run(cfg)
    assert [h["rmse_n"] for h in a.history] == [h["rmse_n"] for h in b.history]
    np.testing.assert_array_equal(a.drive_v, b.drive_v)


# -- 3. the statistics script -------------------------------------------------------------------------
def test_statistics_script_reproduces_a_repeat_from_its_recorded_seed(tmp_path: Path) -> None:
    stats = _stats_script()
    out = tmp_path / "stats.json"
    argv = ["--configs", str(CI), "--variants", "paper", "--repeats", "2", "--epochs", "4",
            "--set", "ilc.max_iterations=3", "--out", str(out), "--runs", str(tmp_path / "runs"), "--quiet"]
    assert stats.main(argv) == 0
    doc = json.loads(out.read_text())
    res = doc["results"]["ci"]["paper"]
    assert res["n_repeats"] == 2 and res["epoch_cap"] == 4 and res["assessment"] == "clipped"
    assert (res["goal_v2"], res["max_fail"]) == (0.01, 500)  # Table 2's
    seeds = [r["seed"] for r in res["repeats"]]
    assert seeds == [7, 8]  # ci's seed + k
    rec = res["repeats"][1]
    cfg = load_config(CI, [o for o in rec["overrides"] if not o.startswith("output.dir=")])
    assert cfg.seed == rec["seed"]
    again = algorithm.run(cfg)
    assert [h["rmse_n"] for h in again.history] == rec["rmse_n"]
    assert res["best_rmse_n"]["mean"] == pytest.approx(np.mean([min(r["rmse_n"]) for r in res["repeats"]]))
    assert "null" not in res and "limits.max_slew_v_per_s=null" in rec["overrides"]
    assert res["machine"]["torch"] == torch.__version__ and res["machine"]["numpy_simd"]
    # each run's CPU seconds and machine are kept in its directory: a later collecting call still has them
    assert all(r["cpu_s"] > 0 and r["machine"] == res["machine"] for r in res["repeats"])
    assert res["cpu_h"] == pytest.approx(sum(r["cpu_s"] for r in res["repeats"]) / 3600.0)
    again_argv = [*argv[:argv.index("--out")], "--run-repeats", "0:0", "--out", str(tmp_path / "collected.json"),
                  *argv[argv.index("--out") + 2:]]
    assert stats.main(again_argv) == 0
    collected = json.loads((tmp_path / "collected.json").read_text())["results"]["ci"]["paper"]
    assert collected["machine"] == res["machine"] and collected["cpu_h"] == res["cpu_h"]
    assert collected["size"]["n_inputs"] == 60 and collected["size"]["buffer_size"] == 9000
    assert res["statistics"]["rank_test"]["window"] == 3 and res["statistics"]["n_runs"] == 2
    assert doc["open_readings"]["raw_error"]["overrides"] == ["ilc.error_reference=raw"]
    # --recompute gives the same statistics from the recorded RMSEs alone, and --table prints them
    before = res["statistics"]
    assert stats.main(["--recompute", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["results"]["ci"]["paper"]["statistics"] == before
    table = stats.markdown_table(json.loads(out.read_text()))
    assert "| ci / `paper` | 2 | 4 |" in table and "| `raw_error` | `ilc.error_reference=raw` | exp13, exp11 | exp13: not run; exp11: not run |" in table


def test_the_first_network_probe_is_iteration_1_of_the_statistics_scripts_repeats(tmp_path: Path, capsys) -> None:
    """``scripts/paper_first_network.py``'s seed k is the statistics script's repeat k: with one epoch cap,
    its iteration-1 RMSE is that repeat's first iteration to the last bit (one machine), and the table
    reads it against the loop's best; an --out it did not write is refused before any run."""
    stats, probe = _stats_script(), load_script("paper_first_network")
    common = ["--configs", str(CI), "--epochs", "4", "--quiet"]
    assert stats.main([*common, "--variants", "paper", "--repeats", "2", "--set", "ilc.max_iterations=3",
                       "--out", str(tmp_path / "stats.json"), "--runs", str(tmp_path / "runs")]) == 0
    res = json.loads((tmp_path / "stats.json").read_text())["results"]["ci"]["paper"]
    assert res["first_rmse_n"]["mean"] == pytest.approx(np.mean([r["rmse_n"][0] for r in res["repeats"]]))
    out = tmp_path / "first.json"
    assert probe.main([*common, "--rungs", "paper", "--seeds", "2", "--out", str(out), "--runs",
                       str(tmp_path / "first"), "--protocol", str(tmp_path / "stats.json")]) == 0
    entry = json.loads(out.read_text())["results"]["ci"]["paper"]
    assert [s["rmse_n"] for s in entry["seeds"]] == [r["rmse_n"][0] for r in res["repeats"]]
    assert [s["seed"] for s in entry["seeds"]] == [r["seed"] for r in res["repeats"]]
    assert entry["size"]["weights"] == 60 * 16 + 2 * 16 + 1 and all(s["cpu_s"] > 0 for s in entry["seeds"])
    ratio = np.exp(np.mean(np.log([s["rmse_n"] / res["best_rmse_n"]["mean"] for s in entry["seeds"]])))
    assert entry["summary"]["first_over_protocol_best"] == pytest.approx(ratio)
    assert f"| ci | (a) the config's size (`paper`) | 60 – 16 (993) | 2 | {entry['summary']['rmse_n']['mean']:.2f}" \
        in probe.markdown_table(json.loads(out.read_text()))
    foreign = tmp_path / "foreign.json"
    foreign.write_text('{"mine": 1}')
    assert probe.main([*common, "--out", str(foreign), "--runs", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert "refusing to overwrite" in err and "Traceback" not in err and not (tmp_path / "never").exists()
    assert foreign.read_text() == '{"mine": 1}'
    assert probe.main(["--table", "--out", str(tmp_path / "none.json")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_statistics_script_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    stats = _stats_script()
    assert stats.main(["--variants", "nope", "--out", str(tmp_path / "s.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --variants: unknown nope") and len(err.splitlines()) == 1
    foreign = tmp_path / "foreign.json"
    foreign.write_text('{"mine": 1}')
    assert stats.main(["--configs", str(CI), "--out", str(foreign), "--runs", str(tmp_path / "runs")]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err and foreign.read_text() == '{"mine": 1}'


@pytest.mark.parametrize("content, words", [("[1, 2]", "not written by scripts/paper_protocol_stats.py"),
                                            (b"\xff\xfe{", "not a JSON file of this script"),
                                            (None, "a folder")])
def test_the_statistics_script_refuses_an_out_it_did_not_write_before_any_run(tmp_path, capsys, content, words):
    out = tmp_path / "stats.json"
    if content is None:
        out.mkdir()
    else:
        out.write_bytes(content.encode() if isinstance(content, str) else content)
    before = None if content is None else out.read_bytes()
    code = _stats_script().main(["--configs", "ci", "--repeats", "1", "--out", str(out), "--runs", str(tmp_path / "r"),
                                 "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and words in err and str(out) in err and "Traceback" not in err, err
    assert not (tmp_path / "r").exists()
    if before is not None:
        assert out.read_bytes() == before


def test_a_call_with_no_finished_repeat_keeps_the_entry_it_has(tmp_path, capsys):
    """``--run-repeats 0:0`` where no run is finished (e.g. after a config change) replaced a complete entry
    with an empty one and then failed with an IndexError."""
    import json

    out = tmp_path / "stats.json"
    entry = {"n_repeats": 10, "repeats": [{"seed": 1}], "best_rmse_n": {"mean": 5.9}}
    out.write_text(json.dumps({"generator": "scripts/paper_protocol_stats.py", "results": {"ci": {"paper": entry}}}))
    before = out.read_bytes()
    code = _stats_script().main(["--configs", "ci", "--repeats", "2", "--run-repeats", "0:0", "--out", str(out),
                                 "--runs", str(tmp_path / "none"), "--quiet"])
    assert code == 0 and "kept as it was" in capsys.readouterr().out
    assert out.read_bytes() == before


# -- issue 30: the cumulative counter derived, the size ladder -------------------------------------------
def test_a_cumulative_run_is_the_reset_run_cut_at_its_stop() -> None:
    """The counter changes only the stop: a real cumulative run equals, to the last bit, the reset run with
    the same seed cut where :func:`derive_cumulative` cuts it (RMSEs, offsets, buffer, epochs)."""
    stats = _stats_script()
    volatile = ("train_wall_s", "iteration_wall_s", "wall_s")
    shorter = 0
    for seed in (8, 7, 9, 10, 11):  # until one where an improvement falls between unimproved iterations
        runs = {}
        for counter in ("reset", "cumulative"):
            cfg = load_config(CI, [*PAPER_LOOP, "ilc.max_unimproved=2", "ilc.max_iterations=10",
                                   f"ilc.unimproved_counter={counter}", f"seed={seed}"])
            runs[counter] = algorithm.run(cfg)
        reset, cumulative = runs["reset"], runs["cumulative"]
        entry = {"n_repeats": 1, "stop_rule": {"max_unimproved": 2, "max_iterations": 10, "min_improvement": 0.0},
                 "repeats": [{"repeat": 0, "rmse_n": [h["rmse_n"] for h in reset.history],
                              "opr_pct": [h["opr_pct"] for h in reset.history],
                              "stop_reason": reset.extra["stop_reason"]}]}
        derived = stats.derive_cumulative(entry)
        assert derived["derived"] == stats.DERIVED_CUMULATIVE and derived["stop_rule"]["unimproved_counter"] == "cumulative"
        cut = derived["repeats"][0]
        assert cut["rmse_n"] == [h["rmse_n"] for h in cumulative.history]  # bit-equal
        assert cut["opr_pct"] == [h["opr_pct"] for h in cumulative.history]
        n = len(cumulative.history)
        assert [{k: v for k, v in h.items() if k not in volatile} for h in cumulative.history] == \
            [{k: v for k, v in h.items() if k not in volatile} for h in reset.history[:n]]
        assert cumulative.best_iteration == cut["best_iteration"]
        shorter += n < len(reset.history)
        if shorter:
            break
    assert shorter, "no seed gave a cumulative run shorter than its reset run: the check compared nothing"


def test_derive_cumulative_leaves_out_a_repeat_the_time_budget_stopped() -> None:
    stats = _stats_script()
    rule = {"max_unimproved": 2, "max_iterations": 10, "min_improvement": 0.0, "unimproved_counter": "reset"}
    reps = [{"repeat": 0, "rmse_n": [5.0, 6.0, 4.0, 7.0, 8.0], "stop_reason": "2 iterations without improvement"},
            {"repeat": 1, "rmse_n": [5.0, 4.0, 6.0], "stop_reason": "time_budget_s"},    # would have gone on
            {"repeat": 2, "rmse_n": [5.0, 6.0, 4.0, 7.0], "stop_reason": "time_budget_s"}]  # cut before its end
    derived = stats.derive_cumulative({"n_repeats": 3, "stop_rule": rule, "repeats": reps})
    assert derived["derived_left_out"] == [1]  # repeat 2: its second unimproved iteration is its last
    assert [r["rmse_n"] for r in derived["repeats"]] == [[5.0, 6.0, 4.0, 7.0]] * 2
    assert derived["repeats"][0]["stop_reason"] == "2 iterations without improvement"
    # a measured cumulative entry is never replaced by a derived one
    results = {"ci": {"paper": {"n_repeats": 3, "stop_rule": rule, "repeats": reps},
                      "cumulative": {"n_repeats": 2, "repeats": []}}}
    stats.add_derived(results)
    assert "derived" not in results["ci"]["cumulative"]


@pytest.mark.parametrize("variant, inputs, hidden, buffer", [("size_300_128", 300, 128, 30000),
                                                             ("size_750_250", 750, 250, 30000),
                                                             ("buffer_paper_iters", 150, 32, 60400)])
def test_the_ladders_rungs_give_the_sizes_they_name(variant: str, inputs: int, hidden: int, buffer: int) -> None:
    stats = _stats_script()
    cfg = load_config(ROOT / "configs" / "exp13.yaml", stats.variant_overrides(variant, 10, name="exp13"))
    assert (algorithm.observation_spec(cfg).size, cfg.ilc.hidden, cfg.ilc.buffer_size) == (inputs, hidden, buffer)
    assert cfg.ilc.init_points == 10000 and cfg.ilc.max_unimproved == 7  # the rest: the config's, the paper's
    with pytest.raises(ValueError, match="buffer_paper_iters: defined for exp13, exp11 only"):
        stats.config_variant("buffer_paper_iters", "ci")


def test_buffer_paper_iters_follows_from_the_committed_paper_runs() -> None:
    """The fixed buffer lengths are ``k * our OPR / the paper's OPR`` of the committed paper runs; exp13's
    paper buffer holds ~3.7 of the paper's iterations (issue 30) and ours held ~1.8 of ours."""
    stats = _stats_script()
    doc = json.loads((ROOT / "results" / "paper_protocol_stats.json").read_text())
    rec = stats.ladder_record(doc["results"])["buffer_paper_iters"]
    for name, used in stats.BUFFER_PAPER_ITERS.items():
        assert rec[name]["buffer_size"] == used, name
        ours_held = rec[name]["our_buffer_size"] / rec[name]["our_points_per_iteration"]
        assert used / rec[name]["our_points_per_iteration"] == pytest.approx(rec[name]["paper_iterations_held"], rel=0.01)
        assert ours_held < rec[name]["paper_iterations_held"]
    assert rec["exp13"]["paper_iterations_held"] == pytest.approx(3.7, abs=0.05)


def test_the_ladder_figure_is_drawn_and_never_replaces_a_foreign_file(tmp_path: Path) -> None:
    from shaker_env.io import is_own_png

    stats = _stats_script()
    doc = json.loads((ROOT / "results" / "paper_protocol_stats.json").read_text())
    png = stats.ladder_figure(doc, tmp_path / "ladder.png")
    assert is_own_png(png)
    foreign = tmp_path / "mine.png"
    foreign.write_bytes(b"not ours")
    with pytest.raises(ValueError, match="refusing to overwrite"):
        stats.ladder_figure(doc, foreign)
    assert foreign.read_bytes() == b"not ours"


def test_cpu_estimates_scale_the_paper_runs_by_the_training_work() -> None:
    stats = _stats_script()
    results = json.loads((ROOT / "results" / "paper_protocol_stats.json").read_text())["results"]
    results = {name: {v: e for v, e in entries.items() if v in ("paper", "cumulative")}  # nothing else measured yet
               for name, entries in results.items()}
    walls = [w for w in results["exp13"]["paper"]["run_wall_s"] if w]
    per_run_h = float(np.mean(walls)) / 3600.0
    assert stats.cpu_estimate(results, "exp13", "raw_error")["cpu_h"] == pytest.approx(5 * per_run_h)
    buffer = stats.cpu_estimate(results, "exp13", "buffer_paper_iters")
    assert buffer["factor"] == pytest.approx(stats.BUFFER_PAPER_ITERS["exp13"] / 30000)
    wide = stats.cpu_estimate(results, "exp13", "size_300_128")
    assert wide["factor"] == pytest.approx((300 * 128 + 2 * 128 + 1) / (150 * 32 + 2 * 32 + 1))
    # measured runs of the variant itself take over; none left to run, no estimate
    done = {"exp13": {**results["exp13"], "raw_error": {"n_repeats": 2, "repeats": [{"cpu_s": 360.0}, {"cpu_s": 540.0}]}}}
    assert stats.cpu_estimate(done, "exp13", "raw_error") == {"cpu_h": 3 * 450.0 / 3600.0, "repeats": 3,
                                                              "basis": "this variant's CPU per run"}
    assert stats.cpu_estimate(done, "exp13", "raw_error", repeats=2) is None
    # measured on one config, the model is corrected on another by its error on the first
    model_s = per_run_h * 3600.0  # exp13's modelled seconds per raw_error run: its paper runs' mean wall
    calibrated = stats.cpu_estimate({**done, "exp11": results["exp11"]}, "exp11", "raw_error")
    assert calibrated["calibration"] == pytest.approx(450.0 / model_s)
    assert calibrated["cpu_h"] == pytest.approx(stats.cpu_estimate(results, "exp11", "raw_error")["cpu_h"] * 450.0 / model_s)


def test_an_entrys_status_says_how_far_its_unfinished_repeats_got() -> None:
    stats = _stats_script()
    entry = {"n_repeats": 3, "cpu_h": 1.25, "missing_repeats": [1, 4],
             "in_progress": [{"repeat": 4, "iterations": 17, "best_iteration": 16, "best_rmse_n": 13.0,
                              "rmse_n": [15.14] + [16.0] * 14 + [13.0, 14.71]}]}
    assert stats._entry_status(entry) == ("3 repeats, 1.25 CPU-h; unfinished: repeat 4 at iteration 17, best 13.00 N "
                                          "at iteration 16 (iteration 1: 15.14 N) (repeats 1 not yet run)")
    assert stats._entry_status({**entry, "in_progress": []}).endswith("(repeats 1, 4 not yet run)")


def test_a_rung_under_way_is_recorded_and_never_replaces_finished_repeats(tmp_path, monkeypatch, capsys) -> None:
    """A rung whose repeats have all started but none finished (the paper's size on the CPU takes days) is
    written with how far it got, and the ladder says so; an entry with finished repeats is kept instead."""
    stats = _stats_script()
    under_way = {"repeats": [], "n_repeats": 0, "missing_repeats": [0], "best_rmse_n": {}, "best_iteration": {},
                 "in_progress": [{"repeat": 0, "iterations": 3, "best_iteration": 3, "best_rmse_n": 60.0,
                                  "rmse_n": [194.0, 80.0, 60.0]}]}
    monkeypatch.setattr(stats, "run_variant", lambda *a, **k: dict(under_way))
    out = tmp_path / "stats.json"
    argv = ["--configs", "exp13", "--variants", "size_1500_500", "--repeats", "5", "--out", str(out), "--quiet"]
    assert stats.main(argv) == 0
    entry = json.loads(out.read_text())["results"]["exp13"]["size_1500_500"]
    assert entry["in_progress"][0]["iterations"] == 3 and "under way" in capsys.readouterr().out
    row = [r for r in stats.ladder_table({"exp13": {"size_1500_500": entry}}) if "size_1500_500" in r][0]
    assert "unfinished: repeat 0 at iteration 3, best 60.00 N at iteration 3 (iteration 1: 194.00 N)" in row
    finished = {"generator": "scripts/paper_protocol_stats.py", "results": {"exp13": {"size_1500_500": {
        "n_repeats": 1, "repeats": [{"rmse_n": [3.0]}]}}}}
    out.write_text(json.dumps(finished))
    assert stats.main(argv) == 0 and "kept as it was" in capsys.readouterr().out
    assert json.loads(out.read_bytes())["results"] == finished["results"]
