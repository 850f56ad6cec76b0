"""ilc_trainer.checkpoint: a run resumes exactly where it stopped, and a damaged or hostile checkpoint fails in one
line naming it, with nothing written."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from run_helpers import CI, ROOT, snapshot, train
from run_helpers import bouncing as _bouncing
from run_helpers import file_config as _file_config
from run_helpers import reference_csv as _csv

from ilc_trainer import algorithm, checkpoint, cli
from shaker_run.config import load_config


# -- damaged and hostile checkpoints (issue 11)
@pytest.fixture(scope="module")
def file_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A finished run on a CSV reference: (run directory, the CSV)."""
    base = tmp_path_factory.mktemp("filerun")
    t, f = _bouncing()
    csv = _csv(base / "ref.csv", t, f)
    out = base / "run"
    assert train("--config", str(_file_config(base, csv)), "--out", str(out)) == 0
    return out, csv


def _resume(out: Path, capsys: pytest.CaptureFixture) -> tuple[int, str]:
    rc = cli.main(["--resume", str(out), "--no-progress"])
    return rc, capsys.readouterr().err


class _Evil:
    def __reduce__(self) -> tuple:
        return (os.system, ("echo pwned > /dev/null",))


def _tamper_state(out: Path, edit: object) -> None:
    path = out / "checkpoint" / "state.json"
    doc = json.loads(path.read_text())
    path.write_text(json.dumps(edit(doc) if callable(edit) else edit))


def _evil_network(out: Path) -> None:
    path = out / "checkpoint" / json.loads((out / "checkpoint" / "state.json").read_text())["network_file"]
    torch.save({"model": _Evil(), "torch_rng": torch.get_rng_state()}, path)


def _wrong_shapes(out: Path) -> None:
    path = out / "checkpoint" / json.loads((out / "checkpoint" / "state.json").read_text())["network_file"]
    blob = torch.load(path, weights_only=True)
    blob["model"] = {k: torch.zeros(v.shape[0] + 1, *v.shape[1:]) for k, v in blob["model"].items()}
    torch.save(blob, path)


def _outside(out: Path) -> None:
    secret = out.parent / "outside.pt"
    shutil.copy(out / "checkpoint" / json.loads((out / "checkpoint" / "state.json").read_text())["network_file"],
                secret)
    _tamper_state(out, lambda d: {**d, "network_file": str(secret)})


def _outside_by_link(out: Path) -> None:
    ckpt = out / "checkpoint"
    name = json.loads((ckpt / "state.json").read_text())["network_file"]
    secret = out.parent / "outside.pt"
    shutil.move(ckpt / name, secret)
    (ckpt / name).symlink_to(secret)


def _truncated_arrays(out: Path) -> None:
    path = out / "checkpoint" / json.loads((out / "checkpoint" / "state.json").read_text())["arrays_file"]
    path.write_bytes(path.read_bytes()[:100])


TAMPERS = {
    "malicious pickle": (_evil_network, "safe loading refused it"),
    "state.json a list": (lambda out: _tamper_state(out, [1, 2]), "expected a JSON object"),
    "state.json not JSON": (lambda out: (out / "checkpoint" / "state.json").write_text("{"), "damaged checkpoint"),
    "no history": (lambda out: _tamper_state(out, lambda d: {k: v for k, v in d.items() if k != "history"}),
                   "'history'"),
    "bad history entry": (lambda out: _tamper_state(out, lambda d: {**d, "history": [{"iteration": 1}]}), "history[0]"),
    "bad numpy rng": (lambda out: _tamper_state(out, lambda d: {**d, "numpy_rng": {"state": 3}}), "numpy_rng"),
    "iteration a string": (lambda out: _tamper_state(out, lambda d: {**d, "iteration": "two"}), "'iteration'"),
    "wrong tensor shapes": (_wrong_shapes, "weights"),
    "file outside the folder": (_outside, "network_file"),
    "file outside via ..": (lambda out: _tamper_state(out, lambda d: {**d, "arrays_file": "../arrays-0001.npz"}),
                            "arrays_file"),
    "symlink outside the folder": (_outside_by_link, "outside the checkpoint folder"),
    "truncated arrays": (_truncated_arrays, "not an array file"),
}


@pytest.mark.parametrize("case", list(TAMPERS))
def test_a_damaged_or_hostile_checkpoint_fails_cleanly(case: str, file_run: tuple, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    shutil.copytree(file_run[0], out, symlinks=True)
    tamper, expected = TAMPERS[case]
    tamper(out)
    before = snapshot(tmp_path)
    rc, err = _resume(out, capsys)
    assert rc == 2, err
    assert expected in err, err
    assert "checkpoint" in err and "Traceback" not in err
    assert "weights_only" not in err  # never the advice to disable safe loading
    assert len(err.strip().splitlines()) == 1
    assert snapshot(tmp_path) == before


def test_an_intact_checkpoint_resumes_and_stale_temporaries_go(file_run: tuple, tmp_path: Path,
                                                               capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    shutil.copytree(file_run[0], out)
    stale = out / "checkpoint" / ".network-0002.pt.abc123.tmp"
    stale.write_bytes(b"half")
    rc, err = _resume(out, capsys)
    assert rc == 0, err
    assert not stale.exists()
    assert (out / "drive.csv").read_bytes() == (file_run[0] / "drive.csv").read_bytes()


def test_resume_refuses_an_edited_reference_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    t, f = _bouncing()
    csv = _csv(tmp_path / "ref.csv", t, f)
    out = tmp_path / "run"
    assert train("--config", str(_file_config(tmp_path, csv)), "--out", str(out)) == 0
    _csv(csv, t, f * 1.01)
    rc, err = _resume(out, capsys)
    assert rc == 2
    assert str(csv) in err and "changed" in err


# -- a history once accepted silently (issue 18)
def test_a_checkpoint_history_longer_than_its_iterations_is_refused(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    fast = ["--rerun", "off", "--no-progress", "--set", "ilc.max_iterations=1", "--set", "ilc.train.epochs=5",
            "--set", "ilc.refine_steps=20", "--set", "output.figures=false"]
    assert cli.main(["--config", str(CI), "--out", str(out), *fast]) == 0
    state = out / "checkpoint" / "state.json"
    doc = json.loads(state.read_text())
    doc["history"] = doc["history"] * 100_000
    state.write_text(json.dumps(doc))
    kept = tmp_path / "kept"
    shutil.copytree(out, kept)
    assert cli.main(["--resume", str(out), "--no-progress", "--rerun", "off"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "state.json" in err[0] and "'history' holds 100000 iterations" in err[0]
    assert (out / "metrics.json").read_bytes() == (kept / "metrics.json").read_bytes()


# -- a bug a mutation check put in that no other test saw (issue 18): the numpy RNG not restored
# (the CI config's drives never depend on it)
def test_a_checkpoint_restores_the_numpy_and_torch_random_streams(tmp_path: Path) -> None:
    """Saved after some draws, loaded into a fresh state: both generators continue where the saved one was."""
    torch.set_num_threads(1)
    config = load_config(ROOT / "configs" / "ci.yaml")
    state = algorithm.initial_state(config)
    state.rng.standard_normal(1234)  # move the stream away from the seed's start
    torch.rand(77)
    checkpoint.save(tmp_path, state, config)
    numpy_next, torch_next = state.rng.standard_normal(5), torch.rand(3)  # what the saved streams give next
    fresh = algorithm.initial_state(config)  # re-seeded: its streams start at the seed again
    assert not np.array_equal(np.random.default_rng(config.seed).standard_normal(5), numpy_next)
    checkpoint.load(tmp_path, fresh, config)
    np.testing.assert_array_equal(fresh.rng.standard_normal(5), numpy_next)
    assert torch.equal(torch.rand(3), torch_next)


# -- the module's own rules --------------------------------------------------------------------------------
def test_the_unimproved_count_replays_the_trainers_rule() -> None:
    """An iteration improves when its RMSE is below the best so far times ``1 - min_improvement``; an improvement
    resets the count, anything else adds one (a new best within the margin too)."""
    history = [{"rmse_n": r} for r in (10.0, 9.0, 8.95, 9.5, 7.0, 7.0)]
    assert checkpoint.unimproved_from_history(history, 0.0) == 1  # 7.0 ties the best: not below it
    assert checkpoint.unimproved_from_history(history[:4], 0.0) == 1  # 8.95 < 9.0 improved; 9.5 did not
    assert checkpoint.unimproved_from_history(history[:4], 0.01) == 2  # 8.95 is within 1 % of 9.0
    assert checkpoint.unimproved_from_history([], 0.01) == 0


def test_only_the_temporaries_of_an_interrupted_write_are_removed(tmp_path: Path) -> None:
    folder = checkpoint.checkpoint_dir(tmp_path)
    assert checkpoint.remove_stale_temporaries(tmp_path) == []  # no folder yet: nothing to do
    folder.mkdir()
    stale = folder / ".state.json.x1.tmp"
    stale.write_text("{")
    kept = [folder / "state.json", folder / "notes.tmp", folder / ".hidden"]
    for p in kept:
        p.write_text("x")
    assert checkpoint.remove_stale_temporaries(tmp_path) == [stale]
    assert not stale.exists() and all(p.exists() for p in kept)


def test_progress_reads_how_far_a_run_got_and_nothing_from_a_damaged_one(file_run: tuple, tmp_path: Path) -> None:
    out = tmp_path / "run"
    shutil.copytree(file_run[0], out)
    metrics = json.loads((out / "metrics.json").read_text())
    got = checkpoint.progress(out)
    assert got is not None and got["iterations"] == len(got["rmse_n"]) >= 1
    # the iterations and the best iteration the run itself reported, the best RMSE that iteration's
    assert (got["iterations"], got["best_iteration"]) == (metrics["n_iterations"], metrics["best_iteration"])
    assert got["rmse_n"][got["best_iteration"] - 1] == pytest.approx(got["best_rmse_n"])
    _tamper_state(out, lambda doc: {**doc, "history": "not a list"})
    assert checkpoint.progress(out) is None
    _tamper_state(out, [1, 2])
    assert checkpoint.progress(out) is None
    assert checkpoint.progress(tmp_path / "absent") is None
