"""Checkpoints of the trainer after every iteration, as plain data only.

A checkpoint is three files in ``<run_dir>/checkpoint/``:

- ``network-NNNN.pt``: ``{"model": state_dict, "torch_rng": ByteTensor}``, read back with
  ``torch.load(..., weights_only=True)`` (tensors only, so a checkpoint cannot execute code);
- ``arrays-NNNN.npz``: the voltage buffer and the best drive, read with ``allow_pickle=False``;
- ``state.json``: counters, best RMSE/offset, history, the NumPy generator state, the config it
  belongs to and the names of the two files above. It is written last (atomically), so it is the
  commit point: an interruption at any moment leaves the previous complete checkpoint in force.
"""

from __future__ import annotations

import io
import json
import math
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from ilc_trainer.state import RefineState, TrainerState
from shaker_env.io import atomic_savez, atomic_write_bytes, atomic_write_json, read_json
from shaker_env.io import samples_sha256 as reference_hash  # noqa: F401 (a resumed run's reference check)
from shaker_run.registry import ResumeError

if TYPE_CHECKING:
    from shaker_run.config import Config

FORMAT_VERSION = 1
_NET_NAME = re.compile(r"^network-\d{4,}\.pt$")
_ARR_NAME = re.compile(r"^arrays-\d{4,}\.npz$")
_ARRAYS = ("buffer_fixed_v", "buffer_v", "best_drive_v", "refine_drive_v", "refine_extrapolated_v",
           "refine_multipliers")


class CheckpointError(ResumeError):
    """A checkpoint that cannot be resumed from; the message names the file and what is wrong.

    A :class:`shaker_run.registry.ResumeError` (a ``ValueError``), so that a caller resuming any method
    through the registry (a sweep) can start the run afresh instead."""


def checkpoint_dir(run_dir: Path) -> Path:
    """Folder holding the checkpoint of ``run_dir``."""
    return Path(run_dir) / "checkpoint"


def remove_stale_temporaries(run_dir: Path) -> list[Path]:
    """Delete the temporary files an interrupted atomic write left in the checkpoint folder."""
    folder = checkpoint_dir(run_dir)
    stale = [p for p in folder.glob(".*.tmp") if p.is_file()] if folder.is_dir() else []
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def _fingerprint(config: Config) -> dict[str, Any]:
    """The parts of the config that decide the result (everything but where outputs go)."""
    data = config.to_dict()
    data.pop("output", None)
    return json.loads(json.dumps(data, default=str))


def save(run_dir: Path, state: TrainerState, config: Config) -> Path:
    """Write the checkpoint of ``state``; returns the ``state.json`` path."""
    folder = checkpoint_dir(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(run_dir)
    tag = f"{state.iteration:04d}"
    net_name, arr_name = f"network-{tag}.pt", f"arrays-{tag}.npz"
    buf = io.BytesIO()
    torch.save({"model": state.net.state_dict(), "torch_rng": torch.get_rng_state()}, buf)
    atomic_write_bytes(folder / net_name, buf.getvalue())
    best = state.best_drive_v if state.best_drive_v is not None else np.zeros(0)
    rs = state.refine_state
    empty = np.zeros(0)
    atomic_savez(folder / arr_name, buffer_fixed_v=state.buffer.fixed_v, buffer_v=state.buffer.appended_v,
                 best_drive_v=best,
                 refine_drive_v=rs.drive_v if rs is not None else empty,
                 refine_extrapolated_v=rs.extrapolated_v if rs is not None else empty,
                 refine_multipliers=rs.multipliers if rs is not None and rs.multipliers is not None else empty,
                 iteration_drives_v=np.asarray(state.iteration_drives_v, dtype=np.float32).reshape(
                     len(state.iteration_drives_v), -1) if state.iteration_drives_v else np.zeros((0, 0), np.float32))
    doc = {
        "format_version": FORMAT_VERSION,
        "iteration": state.iteration,
        "unimproved": state.unimproved,
        "best_rmse_n": state.best_rmse_n,
        "best_offset_n": state.best_offset_n,
        "best_iteration": state.best_iteration,
        "elapsed_s": state.elapsed_s,
        "stop_reason": state.stop_reason,
        "refine_momentum_t": rs.momentum_t if rs is not None else None,
        "refine_steps_done": rs.steps_done if rs is not None else 0,
        "history": state.history,
        "numpy_rng": state.rng.bit_generator.state,
        "network_file": net_name,
        "arrays_file": arr_name,
        "reference_sha256": getattr(state, "reference_sha256", "") or None,
        "reference_key": config.reference_key(),
        "config": _fingerprint(config),
    }
    path = folder / "state.json"
    atomic_write_json(path, doc)
    for old in list(folder.glob("network-*.pt")) + list(folder.glob("arrays-*.npz")):
        if old.name not in (net_name, arr_name):
            old.unlink(missing_ok=True)
    return path


# -- reading it back: every field checked, one message naming the file -------------------------------
def _int(doc: dict[str, Any], key: str, path: Path, lo: int = 0) -> int:
    value = doc.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise CheckpointError(f"{path}: damaged checkpoint: '{key}' should be an integer >= {lo}, got {value!r}")
    return value


def _float(doc: dict[str, Any], key: str, path: Path, finite: bool = True) -> float:
    value = doc.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (finite and not math.isfinite(value)):
        raise CheckpointError(f"{path}: damaged checkpoint: '{key}' should be a {'finite ' if finite else ''}number, "
                              f"got {value!r}")
    return float(value)


def _member(folder: Path, doc: dict[str, Any], key: str, pattern: re.Pattern[str], path: Path) -> Path:
    """The file ``doc[key]`` names, which must be a plain name of the expected form inside ``folder``."""
    name = doc.get(key)
    if not isinstance(name, str) or not pattern.match(name):
        raise CheckpointError(f"{path}: damaged checkpoint: '{key}' should name a file like "
                              f"{pattern.pattern.strip('^$')!r} inside {folder}, got {name!r}")
    target = folder / name
    try:
        inside = target.resolve().parent == folder.resolve()
    except OSError:
        inside = False
    if not inside:
        raise CheckpointError(f"{path}: '{key}' ({name}) leads outside the checkpoint folder {folder}; refused")
    if not target.is_file():
        raise CheckpointError(f"{target}: missing (named by {path.name}'s '{key}'); the checkpoint is incomplete")
    return target


def progress(run_dir: Path) -> dict[str, Any] | None:
    """How far an unfinished run got, from its last checkpoint's ``state.json`` alone (no network or arrays
    read): ``iterations``, ``best_iteration``, ``best_rmse_n`` and each iteration's ``rmse_n``; ``None``
    where there is no readable checkpoint."""
    path = checkpoint_dir(run_dir) / "state.json"
    try:
        doc = read_json(path)
        if not isinstance(doc, dict):
            return None
        history = _history(doc, path)
        return {"iterations": _int(doc, "iteration", path), "best_iteration": _int(doc, "best_iteration", path),
                "best_rmse_n": _float(doc, "best_rmse_n", path), "rmse_n": [float(h["rmse_n"]) for h in history]}
    except (OSError, ValueError, CheckpointError):  # absent, half-written or damaged: nothing to report
        return None


def _history(doc: dict[str, Any], path: Path) -> list[dict[str, Any]]:
    history = doc.get("history")
    if not isinstance(history, list):
        raise CheckpointError(f"{path}: damaged checkpoint: 'history' should be a list of iterations, "
                              f"got {type(history).__name__}")
    for k, entry in enumerate(history):
        ok = isinstance(entry, dict) and all(
            isinstance(entry.get(f), (int, float)) and not isinstance(entry.get(f), bool)
            for f in ("iteration", "rmse_n", "opr_pct", "best_rmse_n"))
        if not ok:
            raise CheckpointError(f"{path}: damaged checkpoint: history[{k}] should hold the numbers iteration, "
                                  "rmse_n, opr_pct and best_rmse_n")
    return history


def _network(target: Path, net: torch.nn.Module) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    try:
        blob = torch.load(io.BytesIO(target.read_bytes()), weights_only=True, map_location="cpu")
    except Exception as exc:  # noqa: BLE001 - any failure of the safe loader means: not our file
        # The loader's own text may advise disabling safe loading: never pass that on.
        raise CheckpointError(f"{target}: not a weights file this trainer wrote (safe loading refused it or it is "
                              f"damaged: {type(exc).__name__}); the checkpoint cannot be resumed") from None
    if not isinstance(blob, dict) or not isinstance(blob.get("model"), dict) \
            or not isinstance(blob.get("torch_rng"), torch.Tensor):
        raise CheckpointError(f"{target}: damaged checkpoint: expected {{'model': state_dict, 'torch_rng': tensor}}")
    expected = net.state_dict()
    got = blob["model"]
    if set(got) != set(expected):
        raise CheckpointError(f"{target}: the weights are of another network (layers {sorted(got)[:4]}, expected "
                              f"{sorted(expected)})")
    for key, tensor in expected.items():
        value = got[key]
        if not isinstance(value, torch.Tensor) or value.shape != tensor.shape or value.dtype != tensor.dtype:
            shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
            raise CheckpointError(f"{target}: weights '{key}' are {shape}, expected {tuple(tensor.shape)} "
                                  f"{tensor.dtype} (another m, decimation or hidden?)")
        if not bool(torch.isfinite(value).all()):
            raise CheckpointError(f"{target}: weights '{key}' hold NaN or infinite values")
    rng = blob["torch_rng"]
    reference = torch.get_rng_state()
    if rng.dtype != torch.uint8 or rng.shape != reference.shape:
        raise CheckpointError(f"{target}: damaged checkpoint: torch_rng should be a uint8 tensor of "
                              f"{tuple(reference.shape)}, got {rng.dtype} {tuple(rng.shape)}")
    return got, rng


def _arrays(target: Path, n_samples: int | None) -> dict[str, np.ndarray]:
    try:
        with np.load(target, allow_pickle=False) as data:
            missing = [k for k in _ARRAYS if k not in data.files]
            if missing:
                raise CheckpointError(f"{target}: damaged checkpoint: missing array(s) {', '.join(missing)}")
            arrays = {k: np.asarray(data[k]) for k in _ARRAYS}
            drives = np.asarray(data["iteration_drives_v"]) if "iteration_drives_v" in data.files else None
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged zip, an object array, a truncated file...
        raise CheckpointError(f"{target}: not an array file this trainer wrote (damaged or holding objects: "
                              f"{type(exc).__name__})") from None
    for key, a in arrays.items():
        if a.ndim != 1 or a.dtype.kind != "f" or not np.all(np.isfinite(a)):
            raise CheckpointError(f"{target}: damaged checkpoint: '{key}' should be a 1-D array of finite floats, "
                                  f"got {a.dtype} {a.shape}")
    if n_samples is not None:
        for key in ("best_drive_v", "refine_drive_v", "refine_extrapolated_v"):
            if arrays[key].size not in (0, n_samples):
                raise CheckpointError(f"{target}: '{key}' has {arrays[key].size} samples, the reference "
                                      f"{n_samples} (another reference length or padding?)")
    out = {k: v.astype(float, copy=True) for k, v in arrays.items()}
    if drives is not None and drives.size:
        if drives.ndim != 2 or drives.dtype.kind != "f" or not np.all(np.isfinite(drives)) or (
                n_samples is not None and drives.shape[1] != n_samples):
            raise CheckpointError(f"{target}: damaged checkpoint: 'iteration_drives_v' should be iterations x "
                                  f"samples finite floats, got {drives.dtype} {drives.shape}")
        out["iteration_drives_v"] = drives.astype(float)
    return out


def load(run_dir: Path, state: TrainerState, config: Config, n_samples: int | None = None) -> None:
    """Restore ``state`` in place from the checkpoint in ``run_dir``.

    Everything is checked before anything is restored: the JSON's fields and types, that the files
    it names are plain names inside the checkpoint folder, that the weights load with torch's safe
    (weights-only) loader and fit ``state.net``, that the arrays are finite 1-D floats of the
    reference's length, the RNG states, the config and (``state.reference_sha256`` set) the
    reference's content.

    Args:
        run_dir: the run directory.
        state: a fresh state of ``config`` (:func:`ilc_trainer.algorithm.initial_state`), restored in place.
        config: the run's config.
        n_samples: the prepared reference's length, when known (the stored drives must have it).

    Raises:
        FileNotFoundError: there is no checkpoint.
        CheckpointError: (a ``ValueError``) it is damaged, hostile, or belongs to another config or
            reference; one message naming the file and the problem.
    """
    folder = checkpoint_dir(run_dir)
    path = folder / "state.json"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir}: no checkpoint to resume from ({path} is missing)")
    remove_stale_temporaries(run_dir)
    try:
        doc = read_json(path)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CheckpointError(f"{path}: damaged checkpoint ({exc})") from None
    if not isinstance(doc, dict):
        raise CheckpointError(f"{path}: damaged checkpoint: expected a JSON object, got {type(doc).__name__}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: unsupported checkpoint format {doc.get('format_version')!r} "
                              f"(expected {FORMAT_VERSION})")
    saved, current = doc.get("config"), _fingerprint(config)
    if not isinstance(saved, dict):
        raise CheckpointError(f"{path}: damaged checkpoint: 'config' should be the run's config, got "
                              f"{type(saved).__name__}")
    if saved != current:
        diff = sorted(_diff_keys(saved, current))
        raise CheckpointError(f"{path}: the checkpoint belongs to a different config (differs in: {', '.join(diff)})")
    # What made the reference (file bytes, generator and seed), not its samples, whose last bits differ between
    # CPUs; a checkpoint from before the key existed is compared by its samples' hash.
    if "reference_key" in doc:
        changed = doc.get("reference_key") != config.reference_key()
    else:
        saved_ref, current_ref = doc.get("reference_sha256"), getattr(state, "reference_sha256", "")
        changed = bool(saved_ref and current_ref and saved_ref != current_ref)
    if changed:
        ref = config.reference
        what = f"the reference file {config.resolve(ref.file)}" if ref.file is not None else "the reference"
        raise CheckpointError(f"{path}: {what} changed since the checkpoint was written (its content hash "
                              "differs); resuming would mix two references: start afresh with --overwrite")
    iteration = _int(doc, "iteration", path)
    unimproved = _int(doc, "unimproved", path) if "unimproved" in doc else None
    best_iteration = _int(doc, "best_iteration", path)
    best_rmse = _float(doc, "best_rmse_n", path, finite=iteration > 0)
    best_offset = _float(doc, "best_offset_n", path)
    elapsed = _float(doc, "elapsed_s", path)
    stop_reason = doc.get("stop_reason", "")
    if not isinstance(stop_reason, str):
        raise CheckpointError(f"{path}: damaged checkpoint: 'stop_reason' should be text, got {stop_reason!r}")
    momentum = doc.get("refine_momentum_t")
    if momentum is not None:
        momentum = _float(doc, "refine_momentum_t", path)
    steps_done = _int(doc, "refine_steps_done", path) if "refine_steps_done" in doc else 0
    history = _history(doc, path)
    # One entry per iteration run, never more than the config allows: a longer one is not this run's
    # (and would be plotted and scored as if it were).
    if iteration > config.ilc.max_iterations or len(history) != iteration:
        raise CheckpointError(f"{path}: damaged checkpoint: 'history' holds {len(history)} iterations and "
                              f"'iteration' is {iteration}; expected one entry per iteration, at most "
                              f"ilc.max_iterations = {config.ilc.max_iterations}")
    if unimproved is None:
        # Without the count a resumed run would stop later than an uninterrupted one and could hand out
        # another best drive; the history holds every iteration's RMSE, so the count is recomputed from it.
        unimproved = unimproved_from_history(history, config.ilc.min_improvement,
                                             config.ilc.unimproved_counter)
        print(f"warning: {path}: the checkpoint has no 'unimproved' count; recomputed from its history as "
              f"{unimproved}", file=sys.stderr)
    numpy_rng = doc.get("numpy_rng")
    try:
        probe = type(state.rng.bit_generator)()
        probe.state = numpy_rng
    except Exception:  # noqa: BLE001 - whatever NumPy objects to
        raise CheckpointError(f"{path}: damaged checkpoint: 'numpy_rng' is not a state of NumPy's "
                              f"{type(state.rng.bit_generator).__name__} generator") from None
    weights, torch_rng = _network(_member(folder, doc, "network_file", _NET_NAME, path), state.net)
    arrays_path = _member(folder, doc, "arrays_file", _ARR_NAME, path)
    arrays = _arrays(arrays_path, n_samples)
    try:
        buffer = type(state.buffer).restore(state.buffer.capacity, arrays["buffer_fixed_v"], arrays["buffer_v"])
    except ValueError as exc:
        raise CheckpointError(f"{arrays_path}: the buffer does not fit this config ({exc})") from None

    # -- all checked: restore ------------------------------------------------------------------------
    state.net.load_state_dict(weights)
    torch.set_rng_state(torch_rng)
    state.buffer = buffer
    best = arrays["best_drive_v"]
    state.best_drive_v = best if best.size else None
    state.rng.bit_generator.state = numpy_rng
    state.iteration, state.unimproved, state.best_iteration = iteration, unimproved, best_iteration
    state.best_rmse_n, state.best_offset_n, state.elapsed_s = best_rmse, best_offset, elapsed
    state.stop_reason = stop_reason
    state.history = list(history)
    drives = arrays.get("iteration_drives_v")
    state.iteration_drives_v = [] if drives is None or len(drives) != len(history) else list(drives)
    refine_u, mult = arrays["refine_drive_v"], arrays["refine_multipliers"]
    if momentum is not None and refine_u.size:
        state.refine_state = RefineState(refine_u, arrays["refine_extrapolated_v"], momentum,
                                         mult if mult.size else None, steps_done)
    else:
        state.refine_state = None


def unimproved_from_history(history: list[dict[str, Any]], min_improvement: float, counter: str = "reset") -> int:
    """The trainer's unimproved-iteration count after ``history``, replayed with its own rule
    (:func:`ilc_trainer.algorithm.run`: an iteration improves when its RMSE is below the best so far
    times ``1 - min_improvement``; with ``counter`` ``reset`` (``ilc.unimproved_counter``) an improvement
    resets the count, with ``cumulative`` it does not)."""
    best, count = math.inf, 0
    for entry in history:
        value = float(entry["rmse_n"])
        improved = value < best * (1.0 - min_improvement)
        count = (0 if improved else count + 1) if counter == "reset" else count + (0 if improved else 1)
        best = min(best, value)
    return count


def _diff_keys(a: Any, b: Any, prefix: str = "") -> set[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: set[str] = set()
        for key in set(a) | set(b):
            out |= _diff_keys(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return set() if a == b else {prefix.rstrip(".")}
