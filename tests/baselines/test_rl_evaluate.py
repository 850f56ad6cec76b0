"""Citable RL results (issue 20): three disjoint splits, the shipped optima, whole-split evaluation,
validation-only selection and the leaderboard."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import load_script

import shaker_env
from shaker_env import score
from shaker_env.env import PLANT_SPLITS, SPLIT_SEEDS, SyntheticReferences
from shaker_env.references import synthetic
from shaker_env.variants import ALL_VARIANTS, REFERENCE_VERSION, VARIANTS_V2

gym.register_envs(shaker_env)
ROOT_DIR = Path(__file__).resolve().parents[2]
#: 2 s references (300 held steps) for the tests that solve QPs
SHORT = {"reference_params": {"duration_s": 2.0, "ramp_s": 0.5}}


@pytest.fixture
def fresh_cache(monkeypatch):
    """An empty optimum cache and shipped-file table for this test (and none left behind)."""
    monkeypatch.setattr(score, "_CACHE", type(score._CACHE)())
    monkeypatch.setattr(score, "_SHIPPED", {})


def _digest(ref) -> str:
    return hashlib.sha1(np.ascontiguousarray(ref.force_n).tobytes()).hexdigest()


def test_the_three_splits_are_disjoint_by_seed_and_by_reference() -> None:
    kinds = ("walking", "static_random")
    # the three disjoint splits (test_plant is the test split's references, each on another plant)
    splits = {s: r for s, r in SPLIT_SEEDS.items() if s not in PLANT_SPLITS}
    assert SPLIT_SEEDS["test_plant"] == SPLIT_SEEDS["test"] and len(splits) == 3
    samplers = {s: SyntheticReferences(kinds, {"duration_s": 2.0, "ramp_s": 0.5}, s) for s in splits}
    seeds = {s: {seed for _, seed in sp.enumerate(2 * 100)} for s, sp in samplers.items()}
    drawn = {s: {sp.draw_seed(np.random.default_rng(k))[1] for k in range(300)} for s, sp in samplers.items()}
    for a in splits:
        assert all(seed in SPLIT_SEEDS[a] for seed in drawn[a] | seeds[a])
        for b in splits:
            if a < b:
                ra, rb = SPLIT_SEEDS[a], SPLIT_SEEDS[b]
                assert max(ra.start, rb.start) >= min(ra.stop, rb.stop), (a, b)  # the ranges do not overlap
                assert seeds[a].isdisjoint(seeds[b]) and drawn[a].isdisjoint(drawn[b]), (a, b)
    assert samplers["validation"].split_size == samplers["test"].split_size == 200
    # by reference: no reference of one split is a reference of another (what an agent could memorise)
    digests = {s: {_digest(sp.make(kind, seed)) for kind, seed in sp.enumerate(60)} for s, sp in samplers.items()}
    assert all(len(d) == 60 for d in digests.values())
    assert digests["train"].isdisjoint(digests["validation"])
    assert digests["train"].isdisjoint(digests["test"])
    assert digests["validation"].isdisjoint(digests["test"])
    env = gym.make("ShakerForceWalking-v1", split="validation", score=False)
    env.reset(seed=5)
    assert env.unwrapped.episode.reference.meta["seed"] in SPLIT_SEEDS["validation"]


#: every -v1 id whose optima ship (ShakerForcePaper-v1's 20 s, 1 ms-held references are solved when scored)
SHIPPED_IDS = {"ShakerForceRL-v1": 400, "ShakerForceBouncing-v1": 100, "ShakerForceWalking-v1": 100,
               "ShakerForceRandomLow-v1": 100, "ShakerForceRandomHigh-v1": 100}


@pytest.mark.parametrize("env_id", SHIPPED_IDS)
def test_the_shipped_optima_cover_both_splits_and_equal_a_fresh_solve(env_id, fresh_cache) -> None:
    doc = json.loads(score.OPTIMUM_FILE.read_text())
    assert score.OPTIMUM_FILE.stat().st_size < 200_000  # a small file
    table = score.shipped_optima()
    env = gym.make(env_id, split="test", score=False)
    task = env.unwrapped.task
    assert table["model"] == score._shipped_model(task.model)
    assert {g["generator_version"] for g in doc["groups"]} == {REFERENCE_VERSION}  # rewrite it on a version bump
    for split in ("validation", "test"):
        sampler, pairs = score.split_references(env_id, split)
        assert len(pairs) == SHIPPED_IDS[env_id]
        for kind in {k for k, _ in pairs}:  # every reference of the split, kind by kind
            first = next(pair for pair in pairs if pair[0] == kind)
            ep = task.episode(np.random.default_rng(0), sampler.make(*first, task.model.fs_hz, task.spec.m))
            group = table["groups"][score._group_key(score.episode_key(ep), task.v_clip_v, task.action_hold)]
            assert {seed for k, seed in pairs if k == kind} <= set(group), (split, kind)
        eps = {pair: task.episode(np.random.default_rng(0), sampler.make(*pair, task.model.fs_hz, task.spec.m))
               for pair in pairs[:8]}
        for (_, seed), ep in eps.items():
            key = score.episode_key(ep)
            entry = table["groups"][score._group_key(key, task.v_clip_v, task.action_hold)][seed]
            assert entry[1] == pytest.approx(np.sqrt(np.mean(ep.reference_n ** 2)), rel=1e-12)
        # a fresh solve on a sample (one reference per kind and split: 0.5-1 s each)
        for (kind, seed), ep in list(eps.items())[:2] if split == "validation" else list(eps.items())[2:4]:
            key = score.episode_key(ep)
            fresh = score.optimum_rmse_n(task.model, ep.reference_n, v_max_v=task.v_clip_v,
                                         action_hold=task.action_hold, key=key, shipped=False)
            shipped = score.optimum_rmse_n(task.model, ep.reference_n, v_max_v=task.v_clip_v,
                                           action_hold=task.action_hold, key=key)
            # each solve's squared RMSE is within the solver's relative gap of the optimum: the RMSEs within it
            assert shipped == pytest.approx(fresh, rel=score.SCORE_TOLERANCE), (split, kind, seed)


#: the -v2 validation/test optima of the single-kind and RL ids ship (rl_optimum_v2.json), and their test_plant
#: optima (rl_optimum_v1_test_plant.json, rl_optimum_v2_test_plant.json); the paper ids' (400 references of 20 s
#: at 1 ms per split) are solved when first scored and cached, as ShakerForcePaper-v1's
_SOLVED_WHEN_SCORED = ("ShakerForcePaper",)
SHIPPED_V2 = [(v.id, split) for v in VARIANTS_V2 for split in ("validation", "test")
              if not v.id.startswith(_SOLVED_WHEN_SCORED)] + [
    (v.id, "test_plant") for v in ALL_VARIANTS if not v.id.startswith(_SOLVED_WHEN_SCORED)]


@pytest.mark.parametrize(("env_id", "split"), SHIPPED_V2)
def test_the_v2_and_shifted_plant_optima_ship_for_every_id(env_id, split, fresh_cache, monkeypatch) -> None:
    env = gym.make(env_id, split=split, score=False)
    task = env.unwrapped.task
    sampler, pairs = score.split_references(env_id, split)
    file = score.optimum_file(sampler.params["version"], split)
    assert file.parent == score.OPTIMUM_FILE.parent and file.stat().st_size < 400_000
    table = score.shipped_optima(file)
    assert table["model"] == score._shipped_model(task.model)  # the nominal model (plants are drawn around it)
    pct = task.plant_mismatch_pct
    assert (pct is not None) == (split == "test_plant")
    eps = [task.episode(np.random.default_rng(0), sampler.make(*pair, task.model.fs_hz, task.spec.m))
           for pair in pairs]
    for (kind, seed), ep in zip(pairs, eps):  # every reference of the split
        group = table["groups"][score._group_key(score.episode_key(ep), task.v_clip_v, task.action_hold, pct)]
        assert seed in group, (kind, seed)
    for ep in eps[:4]:
        entry = table["groups"][score._group_key(score.episode_key(ep), task.v_clip_v, task.action_hold,
                                                 pct)][ep.reference.meta["seed"]]
        assert entry[1] == pytest.approx(np.sqrt(np.mean(ep.reference_n ** 2)), rel=1e-12)
        if pct is not None:
            assert entry[2] == score.plant_fingerprint(ep.model)
    # the scored episode reads it (no QP), and it equals a fresh solve on the episode's model (one reference)
    calls = []
    real = score.optimum_drive_v
    monkeypatch.setattr(score, "optimum_drive_v", lambda *a, **k: calls.append(1) or real(*a, **k))
    ep = eps[1]
    info = score.score_info(task, ep.reference_n, 0.0, score.episode_key(ep), model=ep.model)
    assert not calls
    model = task.model if ep.model is None else ep.model
    fresh = score.optimum_rmse_n(model, ep.reference_n, v_max_v=task.v_clip_v, action_hold=task.action_hold,
                                 key=score.episode_key(ep), shipped=False)
    assert info["rmse_optimum_n"] == pytest.approx(fresh, rel=score.SCORE_TOLERANCE)


def test_the_shifted_plant_optima_are_keyed_by_the_plant(tmp_path, monkeypatch, fresh_cache) -> None:
    files = {(2, "nominal"): tmp_path / "v2.json", (2, "test_plant"): tmp_path / "v2_plant.json"}
    monkeypatch.setattr(score, "OPTIMUM_FILES", files)
    written = score.write_optimum_file("ShakerForceWalking-v2", ("test", "test_plant"), n_episodes=1, command="c")
    assert written == [files[(2, "nominal")], files[(2, "test_plant")]]  # each split to its own file
    plant_doc = json.loads(files[(2, "test_plant")].read_text())
    (group,) = plant_doc["groups"]
    assert group["plant"]["mismatch_pct"] == 10.0 and len(group["optima"]["1000"]) == 3
    nominal = json.loads(files[(2, "nominal")].read_text())["groups"][0]["optima"]["1000"]
    assert group["optima"]["1000"][1] == nominal[1] and group["optima"]["1000"][0] != nominal[0]  # its own plant
    calls = []
    real = score.optimum_drive_v
    monkeypatch.setattr(score, "optimum_drive_v", lambda *a, **k: calls.append(1) or real(*a, **k))
    env = gym.make("ShakerForceWalking-v2", split="test_plant")
    env.reset(seed=0)
    while True:
        _, _, term, trunc, info = env.step(np.zeros(1, np.float32))
        if term or trunc:
            break
    assert not calls and info["rmse_optimum_n"] == group["optima"]["1000"][0]
    assert info["score"] == pytest.approx(0.0, abs=1e-12)
    # another plant under the same reference (the plant draw changed): solved afresh, not read
    group["optima"]["1000"][2] = "0" * 16
    files[(2, "test_plant")].write_text(json.dumps(plant_doc))
    monkeypatch.setattr(score, "_SHIPPED", {})
    monkeypatch.setattr(score, "_CACHE", type(score._CACHE)())
    ep = env.unwrapped.episode
    again = score.score_info(env.unwrapped.task, ep.reference_n, 0.0, score.episode_key(ep), model=ep.model)
    assert len(calls) == 1 and again["rmse_optimum_n"] == pytest.approx(group["optima"]["1000"][0],
                                                                        rel=score.SCORE_TOLERANCE)


def test_the_optimum_file_keeps_each_ids_groups_and_command(tmp_path, fresh_cache) -> None:
    file = tmp_path / "optima.json"
    score.write_optimum_file("ShakerForceWalking-v1", ("test",), file, n_episodes=1, command="walk")
    score.write_optimum_file("ShakerForceBouncing-v1", ("test",), file, n_episodes=1, command="bounce")
    doc = json.loads(file.read_text())
    assert doc["commands"] == {"ShakerForceBouncing-v1": "bounce", "ShakerForceWalking-v1": "walk"}
    assert sorted(g["kind"] for g in doc["groups"]) == ["bouncing", "walking"]


def test_an_optimum_file_written_beside_another_run_keeps_both(tmp_path, monkeypatch, fresh_cache) -> None:
    file = tmp_path / "optima.json"
    real = score._read_groups
    reads = []

    def stale_first(*args):  # the second run read the file before the first one wrote it
        reads.append(1)
        return ({}, {}) if len(reads) == 1 else real(*args)

    score.write_optimum_file("ShakerForceWalking-v1", ("test",), file, n_episodes=1, command="walk")
    monkeypatch.setattr(score, "_read_groups", stale_first)
    score.write_optimum_file("ShakerForceBouncing-v1", ("test",), file, n_episodes=1, command="bounce")
    doc = json.loads(file.read_text())
    assert sorted(g["kind"] for g in doc["groups"]) == ["bouncing", "walking"] and len(doc["commands"]) == 2


def test_a_new_generator_version_or_a_changed_reference_is_solved_afresh(tmp_path, monkeypatch, fresh_cache) -> None:
    file = tmp_path / "optima.json"
    score.write_optimum_file("ShakerForceWalking-v1", ("test",), file, n_episodes=1)
    monkeypatch.setattr(score, "OPTIMUM_FILE", file)
    env = gym.make("ShakerForceWalking-v1", split="test", score=False)
    task = env.unwrapped.task
    ep = task.episode(np.random.default_rng(0), synthetic("walking", seed=1000, version=1, duration_s=5.0))
    key = score.episode_key(ep)
    solved = json.loads(file.read_text())["groups"][0]["optima"]["1000"][0]

    calls = []
    real = score.optimum_drive_v

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(score, "optimum_drive_v", counting)
    hold = task.action_hold
    assert score.optimum_rmse_n(task.model, ep.reference_n, v_max_v=task.v_clip_v, action_hold=hold, key=key) == solved
    assert not calls  # read from the file
    # the generator's version 2 makes another reference under another key: solved, not read
    ep2 = task.episode(np.random.default_rng(0), synthetic("walking", seed=1000, version=2, duration_s=5.0))
    key2 = score.episode_key(ep2)
    assert key2[0] == 2 and key2[1:3] == key[1:3]
    v2 = score.optimum_rmse_n(task.model, ep2.reference_n, v_max_v=task.v_clip_v, action_hold=hold, key=key2)
    assert len(calls) == 1 and v2 != solved
    # a version-1 generator that changed without a version bump: its RMS no longer matches, so it is solved
    doc = json.loads(file.read_text())
    doc["groups"][0]["optima"]["1000"] = [123.0, doc["groups"][0]["optima"]["1000"][1] * 1.01]
    file.write_text(json.dumps(doc))
    monkeypatch.setattr(score, "_SHIPPED", {})
    monkeypatch.setattr(score, "_CACHE", type(score._CACHE)())
    again = score.optimum_rmse_n(task.model, ep.reference_n, v_max_v=task.v_clip_v, action_hold=hold, key=key)
    assert len(calls) == 2 and again == pytest.approx(solved, rel=score.SCORE_TOLERANCE)  # two solves: their gap
    # and a matching entry is what the score uses (123 N is read back, not solved)
    doc["groups"][0]["optima"]["1000"][1] = float(np.sqrt(np.mean(ep.reference_n ** 2)))
    file.write_text(json.dumps(doc))
    monkeypatch.setattr(score, "_SHIPPED", {})
    monkeypatch.setattr(score, "_CACHE", type(score._CACHE)())
    assert score.optimum_rmse_n(task.model, ep.reference_n, v_max_v=task.v_clip_v, action_hold=hold, key=key) == 123.0
    assert len(calls) == 2


def test_zero_and_optimum_policies_score_zero_and_one(fresh_cache) -> None:
    zero = score.evaluate_policy(lambda obs: np.zeros((len(obs), 1)), "ShakerForceRL-v1", 8, "test", batched=True)
    assert len(zero.scores) == 8 and max(abs(s) for s in zero.scores) < 1e-6
    assert set(zero.per_kind()) == {"bouncing", "walking", "static_random", "in_motion_random"}
    single = score.evaluate_policy(lambda obs: np.zeros(1), "ShakerForceRL-v1", 2, "validation")
    assert max(abs(s) for s in single.scores) < 1e-6 and single.split == "validation"
    opt = score.evaluate_optimum("ShakerForceWalking-v1", 2, "test", **SHORT)
    assert len(opt.scores) == 2 and max(abs(s - 1.0) for s in opt.scores) < 1e-6
    assert not any(opt.crashed)
    lo, hi = opt.confidence_interval()
    assert lo <= opt.mean <= hi


def _script(name: str):
    return load_script(name, name)


def test_rl_evaluate_prints_count_ci_and_kinds_and_rejects_bad_policies(capsys, fresh_cache) -> None:
    script = _script("rl_evaluate")
    assert script.main(["--env", "ShakerForceRL-v1", "--policy", "zero", "--episodes", "4"]) == 0
    out = capsys.readouterr().out
    assert "ShakerForceRL-v1 test split, 4 references: mean score 0.000 (95 % CI" in out
    assert "per kind: bouncing 0.000" in out
    assert script.main(["--env", "ShakerForceRL-v1", "--policy", "ppo:no/such.zip"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no/such.zip" in err and "Traceback" not in err


@pytest.mark.parametrize(("policy", "env_id", "split"), [
    ("zero", "ShakerForceRL-v1", "validation"), ("zero", "ShakerForceRL-v1", "test"),
    ("split_probe:policy", "ShakerForceRL-v1", "validation"), ("optimum", "ShakerForceWalking-v1", "validation"),
    ("ppo", "ShakerForceWalking-v1", "validation"), ("zero", "ShakerForceRL-v2", "test_plant"),
    ("optimum", "ShakerForceWalking-v2", "test_plant")])
def test_rl_evaluate_scores_the_split_it_is_given(policy, env_id, split, tmp_path, capsys, monkeypatch,
                                                  fresh_cache) -> None:
    """``--split`` is honoured for every policy kind: the summary names it and every scored seed is one of it."""
    import sys
    import types

    probe = types.ModuleType("split_probe")
    probe.policy = lambda obs: np.zeros(1)  # a MODULE:NAME policy (one observation -> one action)
    monkeypatch.setitem(sys.modules, "split_probe", probe)
    if policy == "ppo":  # an SB3 agent (ALGO:PATH), untrained: what is checked is the split it is scored on
        from stable_baselines3 import PPO

        PPO("MlpPolicy", gym.make(env_id, score=False), n_steps=64, batch_size=64, seed=0,
            device="cpu").save(tmp_path / "agent.zip")
        policy = f"ppo:{tmp_path / 'agent.zip'}"
    script = _script("rl_evaluate")
    summary = tmp_path / "summary.json"
    n = 2 if policy == "optimum" else 4  # the optimum solves one QP per reference
    assert script.main(["--env", env_id, "--policy", policy, "--split", split, "--episodes", str(n),
                        "--json", str(summary)]) == 0
    assert f"{env_id} {split} split, {n} references" in capsys.readouterr().out
    doc = json.loads(summary.read_text())
    assert doc["split"] == split and len(doc["references"]) == n and doc["protocol"] == score.BENCHMARK_PROTOCOL
    assert all(seed in SPLIT_SEEDS[split] for _, seed in doc["references"]), doc["references"]
    if policy == "optimum":  # on test_plant: each reference's own plant's optimum, replayed on that plant
        assert max(abs(x - 1.0) for x in doc["scores"]) < 1e-6


def test_rl_evaluate_replaces_only_its_own_summary_and_names_a_bad_id(tmp_path, capsys, fresh_cache) -> None:
    script = _script("rl_evaluate")
    mine = tmp_path / "mine.json"
    mine.write_text('{"my": "notes"}\n')
    args = ["--env", "ShakerForceRL-v1", "--policy", "zero", "--episodes", "2"]
    for target, words in ((mine, "not a summary of this script"), (tmp_path, "a folder")):
        assert script.main([*args, "--json", str(target)]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1
    assert mine.read_text() == '{"my": "notes"}\n'
    summary = tmp_path / "summary.json"
    assert script.main([*args, "--json", str(summary)]) == 0
    assert script.main([*args, "--json", str(summary)]) == 0  # its own: replaced
    assert json.loads(summary.read_text())["episodes"] == 2
    capsys.readouterr()
    assert script.main(["--write-optimum", "--env", "Bogus-v1"]) == 2
    err = capsys.readouterr().err
    assert "Bogus-v1" in err and err.count("\n") == 1 and "Traceback" not in err


def test_early_stop_and_best_checkpoint_read_the_validation_split_only(monkeypatch) -> None:
    import baselines.rl as rl

    scripted = iter([0.1, 0.5, 0.3, 0.2, 0.15, 0.9, 0.9])
    probe = np.linspace(-1, 1, 150, dtype=np.float32)[None]
    seen: list[tuple[str, float, float]] = []

    def fake_evaluate(policy, env_id, n_episodes=None, split="test", **kwargs):
        if split != "validation":
            raise AssertionError(f"training read the {split} split")
        s = next(scripted)
        seen.append((split, s, float(policy(probe)[0, 0])))
        return score.Evaluation(env_id, split, [s], [0.0], [("walking", 2000)], [False])

    monkeypatch.setattr(rl, "evaluate_policy", fake_evaluate)
    hp = rl.load_hyperparams("ppo", "ShakerForceWalking-v1")
    hp.update(n_envs=2, n_steps=64, batch_size=64, n_epochs=2, learning_rate=1e-2, patience=3)
    agent, norm, curve = rl.train("ppo", "ShakerForceWalking-v1", timesteps=2048, seed=0, eval_every=128,
                                  hyperparams=hp, env_kwargs=SHORT, progress=False)
    assert [s for s, _, _ in seen] == ["validation"] * len(seen)
    means = curve.mean_scores
    assert means == [0.1, 0.5, 0.3, 0.2, 0.15]  # stopped: three evaluations without a new best
    assert curve.stopped_early and curve.steps[-1] < 2048
    assert curve.best_step == curve.steps[1]
    kept = rl.batched_policy(agent, norm)(probe)[0, 0]
    assert kept == pytest.approx(seen[1][2], abs=1e-6)  # the weights of the best validation evaluation
    assert abs(seen[-1][2] - seen[1][2]) > 1e-4  # which training had moved on from


def test_leaderboard_is_generated_from_the_results_json(tmp_path) -> None:
    script = _script("rl_baselines")
    kinds = {"walking": 0.0, "bouncing": 0.0}
    rng = np.random.default_rng(0)

    def row(method, seed, scores):
        return {"method": method, "seed": seed, "split": "test", "episodes": len(scores), "mean_score": float(np.mean(scores)),
                "ci95": [0, 0], "per_kind": {k: float(np.mean(scores[i::2])) for i, k in enumerate(kinds)},
                "scores": list(scores), "steps": 4096 if method == "ppo" else 0, "best_step": 2048,
                "gradient_updates": 40, "train_wall_s": 100.0 + seed if seed is not None else 0.0}

    ppo = [rng.uniform(0.3, 0.9, 40) for _ in range(3)]
    doc = {"env_id": "ShakerForceRL-v1", "command": "python scripts/rl_baselines.py --algos zero,ppo", "curves": [],
           "runs": [row("zero", None, np.zeros(40))] + [row("ppo", k, s) for k, s in enumerate(ppo)]}
    path = tmp_path / "board.json"
    path.write_text(json.dumps(doc))
    assert script.main(["--from-json", str(path), "--out", str(tmp_path / "board")]) == 0
    summary = json.loads((tmp_path / "board.json").read_text())["summary"]
    per_ref = np.mean(ppo, axis=0)
    assert summary["ppo"]["mean_score"] == pytest.approx(np.mean([s.mean() for s in ppo]))
    lo, hi = summary["ppo"]["ci95"]  # seeds x references bootstrap: wider than the references' t-interval alone
    ref_lo, ref_hi = summary["ppo"]["ci95_references"]
    assert lo < per_ref.mean() < hi and ref_lo < per_ref.mean() < ref_hi
    assert ref_hi - ref_lo < 2 * 2.03 * per_ref.std(ddof=1) / np.sqrt(40) * 1.01
    board = (tmp_path / "board.md").read_text()
    ppo_row = next(line for line in board.splitlines() if line.startswith("| PPO"))
    assert f"{summary['ppo']['mean_score']:.3f} ({lo:.3f} – {hi:.3f})" in ppo_row and "100 – 102 s" in ppo_row
    assert ", ".join(f"{s.mean():.3f}" for s in ppo) in ppo_row
    assert f"{summary['ppo']['iqm']:.3f} ({summary['ppo']['iqm_ci95'][0]:.3f} – " in ppo_row
    assert "| SAC (`configs/rl/sac.yaml`) | not re-measured" in board
    assert doc["command"] in board
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert script.main(["--from-json", str(bad), "--out", str(tmp_path / "x")]) == 2


def test_a_warm_started_ppo_starts_where_its_bc_agent_is() -> None:
    from baselines.bc import train_bc
    from baselines.rl import evaluate_agent, load_hyperparams, train

    env_id = "ShakerForceWalking-v1"
    hp = load_hyperparams("ppo", env_id)
    hp.update(n_envs=2, n_steps=64, batch_size=64, n_epochs=2)
    bc, bc_norm, _ = train_bc(env_id, n_references=1, epochs=20, env_kwargs=SHORT, hyperparams=hp)
    bc_score = evaluate_agent(bc, env_id, 2, bc_norm, split="validation", **SHORT).mean
    _, _, curve = train("ppo", env_id, timesteps=128, eval_every=128, eval_episodes=2, hyperparams=hp,
                        env_kwargs=SHORT, progress=False, warm_start=(bc, bc_norm))
    assert curve.steps[0] == 0 and curve.mean_scores[0] == pytest.approx(bc_score, abs=1e-9)


def test_zoo_schedules_and_hyperparameter_files_are_parsed_or_rejected() -> None:
    from baselines.rl import HyperparamError, schedule

    lr = schedule("lin_3.0e-4", "learning_rate")
    assert lr(1.0) == pytest.approx(3e-4) and lr(0.25) == pytest.approx(7.5e-5) and lr(0.0) == 0.0
    assert schedule(1e-3, "learning_rate") == 1e-3
    for bad in ("lin_", "lin_-1", "fast", 0, True):
        with pytest.raises(HyperparamError, match="learning_rate"):
            schedule(bad, "learning_rate")
    script = _script("rl_baselines")
    lowlr = str(ROOT_DIR / "configs" / "rl" / "ppo_lowlr.yaml")
    assert script.hyperparam_files(f"ppo={lowlr}", ["ppo"]) == {"ppo": lowlr}
    for bad in ("ppo=no/such.yaml", f"bc={lowlr}", lowlr):
        with pytest.raises(ValueError, match="--hyperparams"):
            script.hyperparam_files(bad, ["ppo", "bc"])
