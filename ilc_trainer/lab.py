"""The lab loop: play the drive, measure the response, correct the drive from the *measured* error, repeat.

The offline drive is optimal for the model; the shaker in the lab never is the model. Like a
commercial time-waveform-replication controller, the loop plays the drive at a reduced level, reads
what the DAQ recorded, and corrects the drive with the model only as the learning direction::

    python -m ilc_trainer lab init RUN_DIR [--level 0.5]      # RUN_DIR/lab/play01/drive.csv
    python -m ilc_trainer lab next RUN_DIR --measured FILE    # the response to the last play -> the next drive
    python -m ilc_trainer lab status RUN_DIR                  # the plays so far

One ``lab next``, top to bottom (:func:`next_play`):

1. read the DAQ file of the last play (``t_s`` plus ``acceleration_m_s2`` or ``force_n``, optionally
   ``displacement_m``) and place it on the drive's time grid by its time column (resampled);
2. check it: long enough, finite, not clipped, correlated with the prediction, no lag beyond the bound;
3. score the play against the reference at its level (RMSE, r, e, c, OPR, peak displacement, lag);
4. refit the model (parameters and latency) from all plays and keep whichever predicts them better;
   with ``lab.train_network`` (trainer runs) also train the run's network on the measured plays and
   report its drive (:mod:`ilc_trainer.lab_network`);
5. correct: one QP (:func:`shaker_env.qp.solve_qp`) from the measured state: the measured force and
   displacement (scaled to full level) plus the model's response to the correction, under
   ``|V| <= v_max`` and the predicted displacement within the stroke less ``stroke_margin_m``, ending
   at rest, with the run-out the DAQ recorded as part of the horizon (target: no force);
6. choose the next level: up by ``max_level_step`` when the measurement confirmed the prediction and
   the stroke held, else held (or lowered after a stroke excess), always with the reason;
7. write the play's files and the next play's drive and prediction, then ``status.json``,
   ``report.md``, ``rmse_per_play.png`` and ``lab.rrd`` (a ``play`` timeline).

Plays belong to their run: nothing deletes or replaces a play; the measured DAQ file is copied into
its play folder; every file is written atomically; ``lab next`` with the file it already took is a
no-op, so a crash between two steps loses nothing.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ilc_trainer.config import Config, LabConfig, load_config
from ilc_trainer.lab_network import NETWORK_DRIVE_NAME, NETWORK_PLAYS, learn_plant
from shaker_env.identify import IdentificationError, fit_time_domain
from shaker_env.io import atomic_write_bytes, atomic_write_csv, atomic_write_json, atomic_write_text, read_csv
from shaker_env.limits import runout_samples, simulate_with_runout, voltage_limit_v
from shaker_env.metrics import best_offset_n, evaluate, scalar_metrics
from shaker_env.model import ShakerModel
from shaker_env.params import ShakerParams
from shaker_env.qp import OptimalSolveError, solve_qp

LAB_DIR = "lab"
STATUS_NAME = "status.json"
#: the most plays one run keeps (the folder names have two digits)
MAX_PLAYS = 99
#: a measured signal with this many equal consecutive samples at its extreme is clipped
CLIP_RUN_SAMPLES = 5
#: the correction's planning never plans beyond this share of the stroke, whatever the margin
MAX_STROKE_SHARE = 0.999
#: the correction QP's gap and feasibility tolerance: a step, not a certificate (the next play measures it
#: anyway). At 1e-4 the stroke is met to 5 um before the check that follows, the objective to 0.01 %.
STEP_TOLERANCE = 1e-4
#: plays the refit uses (the latest)
REFIT_PLAYS = 2
#: below this the displacement estimated from a force has no authority (the accelerometer's band), Hz
DISPLACEMENT_HIGHPASS_HZ = 0.3


class LabError(ValueError):
    """A lab step cannot be taken; the message names the file and what is wrong. Nothing was written."""


# -- the run and its plays ----------------------------------------------------------------------
@dataclass
class LabRun:
    """A finished run with its lab folder: the config, the reference, the model and the settings."""

    run_dir: Path
    config: Config
    settings: LabConfig
    reference_n: np.ndarray
    offset_n: float
    model: ShakerModel
    v_max_v: float
    n_runout: int

    @property
    def lab_dir(self) -> Path:
        """``RUN_DIR/lab``."""
        return self.run_dir / LAB_DIR

    @property
    def fs_hz(self) -> float:
        """The sampling rate of drive and reference, Hz."""
        return self.model.fs_hz

    @property
    def target_n(self) -> np.ndarray:
        """The force to reproduce at full level (reference plus the run's offset), N."""
        return self.reference_n + self.offset_n

    def play_dir(self, k: int) -> Path:
        """``lab/playNN``."""
        return self.lab_dir / f"play{k:02d}"

    def stroke_limit_m(self) -> float:
        """The displacement the loop plans to: the stroke less ``stroke_margin_m``."""
        stroke = self.model.params.stroke_m
        return min(stroke - self.settings.stroke_margin_m, MAX_STROKE_SHARE * stroke)


def open_run(run_dir: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> LabRun:
    """Read a finished run directory (any method's) for the lab loop."""
    run_dir = Path(run_dir)
    cfg_path, metrics_path, drive_path = run_dir / "config.yaml", run_dir / "metrics.json", run_dir / "drive.csv"
    for path in (cfg_path, metrics_path, drive_path):
        if not path.is_file():
            raise LabError(f"{run_dir}: not a finished run directory ({path.name} is missing)")
    config = load_config(cfg_path, list(overrides))
    try:
        metrics = json.loads(metrics_path.read_text())
        offset = float(metrics.get("offset_n", 0.0))
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise LabError(f"{metrics_path}: not a metrics file of this project ({exc})") from None
    reference = config.build_reference()
    model = config.build_model(stroke_mode="ignore")
    v_max = voltage_limit_v(model, config.lab.v_max, "lab.v_max")
    return LabRun(run_dir, config, config.lab, reference.force_n, offset, model, v_max, runout_samples(model))


def read_drive(path: Path) -> np.ndarray:
    """``voltage_v`` of a ``drive.csv`` (``t_s,voltage_v``)."""
    try:
        volts = read_csv(path)["voltage_v"]
    except (OSError, ValueError, KeyError) as exc:
        raise LabError(f"{path}: not a drive file (t_s,voltage_v): {exc}") from None
    if volts.ndim != 1 or volts.size < 2 or not np.all(np.isfinite(volts)):
        raise LabError(f"{path}: expected a column voltage_v of finite samples")
    return volts


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise LabError(f"{path}: cannot be read ({exc})") from None
    if not isinstance(data, dict):
        raise LabError(f"{path}: expected a JSON object")
    return data


def plays(run: LabRun) -> list[dict[str, Any]]:
    """The plays so far, each its ``play.json`` (plus ``measured`` metrics once its response was taken)."""
    out = []
    k = 1
    while run.play_dir(k).is_dir():
        info_path = run.play_dir(k) / "play.json"
        if not info_path.is_file():
            break
        info = _read_json(info_path)
        measured = run.play_dir(k) / "measured.json"
        if measured.is_file():
            info["measured"] = _read_json(measured)
        out.append(info)
        k += 1
    return out


@contextmanager
def lab_lock(run: LabRun, what: str) -> Iterator[None]:
    """One lab step at a time, and never during a run in the same directory: the run directory's own lock."""
    from ilc_trainer.rundir import RunDirError, lock

    try:
        with lock(run.run_dir, what):
            yield
    except RunDirError as exc:
        raise LabError(str(exc)) from None


# -- step 1-2: read and align a DAQ file ---------------------------------------------------------
@dataclass
class MeasuredPlay:
    """A DAQ file placed on the drive's time grid.

    Attributes:
        force_n: measured force on the grid ``k / fs`` (drive and the run-out the file covers), N.
        displacement_m: measured displacement on the same grid, m (``None``: no sensor).
        covered: samples of the grid the file covers (at least the drive).
        file_fs_hz: the file's own sampling rate, Hz.
        resampled: whether the file was resampled onto the grid.
        sha256: the file's content hash.
        raw: the file's bytes (copied into the play folder).
    """

    force_n: np.ndarray
    displacement_m: np.ndarray | None
    covered: int
    file_fs_hz: float
    resampled: bool
    sha256: str
    raw: bytes


def _rows_one_by_one(path: Path, lines: list[tuple[int, str]], names: list[str], wanted: tuple[int, ...]) -> np.ndarray:
    """The data rows parsed one at a time (CSV quoting allowed); :class:`LabError` names the first bad line."""
    rows = []
    for lineno, ln in lines[1:]:
        cells = next(csv.reader([ln]))
        if len(cells) < len(names):
            raise LabError(f"{path}: line {lineno}: {len(cells)} values, expected {len(names)}")
        try:
            vals = [float(cells[c]) for c in wanted]
        except ValueError:
            raise LabError(f"{path}: line {lineno}: not a number in {ln.strip()[:60]!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise LabError(f"{path}: line {lineno}: NaN or infinite value")
        rows.append(vals)
    return np.asarray(rows, dtype=float).reshape(len(rows), len(wanted))


def read_measured(path: Path, fs_hz: float, n_drive: int, n_total: int, moving_mass_kg: float) -> MeasuredPlay:
    """Read a DAQ file and place it on the grid ``k / fs_hz``, ``k = 0 .. n_total - 1`` by its time column.

    The file may start before and end after the drive and have another rate (linear interpolation).
    Raises :class:`LabError` naming the file (and the line) for anything that cannot be the response.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise LabError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise LabError(f"{path}: not a text (UTF-8) CSV file") from None
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise LabError(f"{path}: empty file (expected a header t_s,acceleration_m_s2 or t_s,force_n)")
    header_line, header = lines[0]
    names = [c.strip().lower() for c in next(csv.reader([header]))]
    if "t_s" not in names or not ({"acceleration_m_s2", "force_n"} & set(names)):
        raise LabError(f"{path}: line {header_line}: expected columns t_s and acceleration_m_s2 or force_n "
                       f"(optionally displacement_m), got {', '.join(names)}")
    col_t = names.index("t_s")
    col_f = names.index("force_n") if "force_n" in names else names.index("acceleration_m_s2")
    col_x = names.index("displacement_m") if "displacement_m" in names else None
    wanted = (col_t, col_f) + ((col_x,) if col_x is not None else ())
    try:  # the fast path; a file it cannot read is read row by row, for the message naming the line
        data = np.loadtxt(io.StringIO("\n".join(ln for _, ln in lines[1:])), delimiter=",", usecols=wanted,
                          ndmin=2, dtype=float)
        if data.shape[0] != len(lines) - 1 or not np.all(np.isfinite(data)):
            raise ValueError("ragged or not finite")
    except ValueError:
        data = _rows_one_by_one(path, lines, names, wanted)
    if data.shape[0] < 16:
        raise LabError(f"{path}: only {data.shape[0]} samples: too short to be the response to a {n_drive}-sample "
                       "drive")
    t = data[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        bad = int(np.argmax(dt <= 0)) + 1
        raise LabError(f"{path}: line {lines[1 + bad][0]}: time does not increase")
    file_fs = 1.0 / float(np.median(dt))
    force = data[:, 1] * (moving_mass_kg if names[col_f] == "acceleration_m_s2" else 1.0)
    disp = data[:, 2] if col_x is not None else None
    for values, label in ((force, names[col_f]), (disp, "displacement_m")):
        if values is None:
            continue
        peak = np.max(np.abs(values))
        at_peak = np.abs(np.abs(values) - peak) <= 1e-12 * max(peak, 1e-300)
        run = longest_run(at_peak)
        if peak > 0 and run >= CLIP_RUN_SAMPLES:
            raise LabError(f"{path}: {label} is clipped: {run} consecutive samples at +-{peak:.6g} "
                           "(the DAQ's range was exceeded); lower the range's gain or the level and play again")
    grid = np.arange(n_total) / fs_hz
    t_end_drive = (n_drive - 1) / fs_hz
    tol = 0.5 / max(fs_hz, file_fs)
    if t[0] > tol or t[-1] < t_end_drive - tol:
        raise LabError(f"{path}: covers {t[0]:.4g} s to {t[-1]:.4g} s, but the drive runs from 0 to {t_end_drive:.4g} s "
                       "(t_s = 0 at the drive's first sample): too short, or not the response to this drive")
    covered = int(min(n_total, np.searchsorted(grid, t[-1] + tol, side="right")))
    resampled = abs(file_fs - fs_hz) > 1e-6 * fs_hz or abs(t[0]) > 1e-9 or t.size < covered
    g = grid[:covered]
    f_grid = np.interp(g, t, force)
    x_grid = np.interp(g, t, disp) if disp is not None else None
    return MeasuredPlay(f_grid, x_grid, covered, file_fs, bool(resampled), hashlib.sha256(raw).hexdigest(), raw)


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of ``True`` in ``mask``."""
    if not mask.any():
        return 0
    padded = np.concatenate([[0], mask.astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(padded))
    return int(np.max(edges[1::2] - edges[::2]))


def best_lag_samples(measured: np.ndarray, predicted: np.ndarray, max_lag: int) -> tuple[int, float]:
    """The lag (samples, > 0: the measurement is late) maximising the cross-correlation, and its correlation."""
    a = measured - measured.mean()
    b = predicted - predicted.mean()
    n = a.size
    size = 1 << int(np.ceil(np.log2(2 * n)))
    xc = np.fft.irfft(np.fft.rfft(a, size) * np.conj(np.fft.rfft(b, size)), size)
    lags = np.concatenate([np.arange(0, max_lag + 1), np.arange(-max_lag, 0)])
    values = xc[lags % size]
    i = int(np.argmax(values))
    denom = float(np.linalg.norm(a) * np.linalg.norm(b)) or 1.0
    return int(lags[i]), float(values[i] / denom)


# -- step 3: score ------------------------------------------------------------------------------
def score_play(run: LabRun, level: float, force_n: np.ndarray, displacement_m: np.ndarray | None,
               n_drive: int) -> dict[str, Any]:
    """Metrics of a measured play against the reference at its level (offset least-squares)."""
    target = level * run.target_n
    f = force_n[:n_drive]
    off = best_offset_n(target, f)
    m = scalar_metrics(evaluate(target + off, f, tolerance_n=run.config.tolerance_n, fs_hz=run.fs_hz))
    m["offset_n"] = off
    m["level"] = level
    m["rmse_full_level_n"] = m["rmse_n"] / level
    if displacement_m is not None:
        m["peak_displacement_m"] = float(np.max(np.abs(displacement_m)))
    if force_n.size > n_drive:
        m["runout_peak_force_n"] = float(np.max(np.abs(force_n[n_drive:])))
    return m


# -- step 4: refit ------------------------------------------------------------------------------
def refit(run: LabRun, history: list[tuple[np.ndarray, np.ndarray]], current: ShakerParams) -> dict[str, Any]:
    """Fit the model to the plays' (drive, measured force) pairs; report both fits and what changed."""
    try:
        fit = fit_time_domain([d for d, _ in history], [f for _, f in history], run.fs_hz, current)
    except (IdentificationError, ValueError) as exc:
        return {"used": False, "error": str(exc)}
    nominal = run.model.params
    model_nrmse = _nrmse(run.model, history)
    better = fit.nrmse < model_nrmse
    return {"used": bool(better), "params": fit.params.to_dict(), "nrmse_fit": fit.nrmse,
            "nrmse_model": model_nrmse, "changes_pct": fit.changes_pct(nominal), "nfev": fit.nfev}


def _nrmse(model: ShakerModel, history: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """RMS of (model's force - measured) over RMS of measured, over all plays."""
    err = np.concatenate([model.simulate(d).force_n - f for d, f in history])
    meas = np.concatenate([f for _, f in history])
    return float(np.sqrt(np.mean(err**2)) / max(np.sqrt(np.mean(meas**2)), 1e-12))


# -- step 5: correct ----------------------------------------------------------------------------
def estimate_displacement(model: ShakerModel, drive_v: np.ndarray, force_n: np.ndarray) -> np.ndarray:
    """Displacement without a sensor: the model's, corrected by the double integral of the force error over m.

    Above :data:`DISPLACEMENT_HIGHPASS_HZ` the force measured as mass x acceleration fixes the motion;
    below it the model's displacement stands.
    """
    sim = model.simulate(drive_v)
    err = (force_n - sim.force_n) / model.params.moving_mass_kg
    n = err.size
    freqs = np.fft.rfftfreq(n, 1.0 / model.fs_hz)
    spec = np.fft.rfft(err)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(freqs > 0, -1.0 / (2 * np.pi * np.maximum(freqs, 1e-12)) ** 2, 0.0)
    gain *= 1.0 / (1.0 + (DISPLACEMENT_HIGHPASS_HZ / np.maximum(freqs, 1e-12)) ** 4)
    return sim.displacement_m + np.fft.irfft(spec * gain, n)


@dataclass
class Correction:
    """The next full-level drive and what the QP predicts for it at full level."""

    drive_v: np.ndarray
    force_n: np.ndarray
    displacement_m: np.ndarray
    qp_s: float
    status: str


def correct(run: LabRun, model: ShakerModel, drive_full_v: np.ndarray, force_full_n: np.ndarray,
            displacement_full_m: np.ndarray, gain: float = 1.0) -> Correction:
    """One QP step from the measured state (all arrays at full level, over drive and covered run-out).

    ``gain`` scales the QP's correction (the prediction with it): the limits still hold, the set they
    allow being convex and containing the measured state.
    """
    n_drive = drive_full_v.size
    horizon = force_full_n.size
    v0 = np.concatenate([drive_full_v, np.zeros(horizon - n_drive)])
    target = np.concatenate([run.target_n, np.zeros(horizon - n_drive)])
    v_bound = np.concatenate([np.full(n_drive, run.v_max_v), np.zeros(horizon - n_drive)])  # 0 V after the drive
    limit = run.stroke_limit_m()
    terminal = model.simulate(v0).final_state
    x0 = displacement_full_m
    for attempt in range(2):
        try:
            sol = solve_qp(model, target, v_bound, limit, optimise_offset=False, end_at_rest=True,
                           drive_offset_v=v0, force_offset_n=force_full_n, displacement_offset_m=x0,
                           terminal_offset=terminal, drive_weight_n2_per_v2=run.settings.drive_weight,
                           tolerance=STEP_TOLERANCE, error_variables=False,
                           limits=run.config.drive_limits(), fs_hz=run.fs_hz)
            break
        except OptimalSolveError as exc:
            if attempt:
                raise LabError(f"the correction step failed: {exc}") from None
            # No correction brings the measured state back within the limit (the plant is far from the
            # model): plan from the state clipped to it; the level is then lowered to what the true
            # prediction allows.
            x0 = np.clip(displacement_full_m, -limit, limit)
    drive = np.clip(v0 + gain * sol.correction_v, -run.v_max_v, run.v_max_v)[:n_drive]
    force = force_full_n + gain * (sol.force_n - force_full_n)
    disp = displacement_full_m + gain * (sol.displacement_m - x0)
    return Correction(drive, force, disp, sol.solve_s + sol.build_s, sol.certificate["status"])


# -- the verbs ----------------------------------------------------------------------------------
def _write_play(run: LabRun, k: int, level: float, drive_full_v: np.ndarray, force_full_n: np.ndarray,
                displacement_full_m: np.ndarray, info: dict[str, Any]) -> dict[str, Any]:
    """Write ``playNN``'s drive (at ``level``), its prediction and ``play.json``; returns the play info."""
    d = run.play_dir(k)
    d.mkdir(parents=True, exist_ok=True)
    drive = level * drive_full_v
    if np.max(np.abs(drive)) > run.v_max_v * (1 + 1e-9):
        raise LabError(f"play {k}: the drive would exceed {run.v_max_v:g} V; nothing written")
    predicted_peak = level * float(np.max(np.abs(displacement_full_m)))
    if predicted_peak > run.model.params.stroke_m:
        raise LabError(f"play {k}: the predicted displacement {100 * predicted_peak:.2f} cm exceeds the stroke; "
                       "nothing written")
    t = np.arange(drive.size) / run.fs_hz
    tp = np.arange(force_full_n.size) / run.fs_hz
    atomic_write_csv(d / "predicted.csv", {"t_s": tp, "force_n": level * force_full_n,
                                           "displacement_m": level * displacement_full_m})
    atomic_write_csv(d / "drive.csv", {"t_s": t, "voltage_v": drive})
    info = dict(info, play=k, level=float(level), n_samples=int(drive.size), fs_hz=run.fs_hz,
                peak_voltage_v=float(np.max(np.abs(drive))), predicted_peak_displacement_m=predicted_peak,
                stroke_limit_m=run.stroke_limit_m(), drive_sha256=hashlib.sha256((d / "drive.csv").read_bytes()).hexdigest())
    atomic_write_json(d / "play.json", info)  # last: a play exists once its play.json does
    return info


def init(run_dir: str | Path, level: float | None = None, overrides: list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """``lab init``: the first play, the run's drive at ``level`` (default ``lab.first_level``), checked for the stroke.

    The level is lowered where the drive at that level would leave the stroke (less the margin) on the
    model or on a corner of the robust region. Returns the play's info.
    """
    run = open_run(run_dir, overrides)
    if level is not None and not (isinstance(level, (int, float)) and 0 < level <= 1):
        raise LabError(f"--level: expected a share of the drive in (0, 1], got {level!r}")
    level = float(run.settings.first_level if level is None else level)
    with lab_lock(run, "lab init"):
        existing = plays(run)
        if existing:
            raise LabError(f"{run.lab_dir}: already initialised ({len(existing)} play(s)); continue with "
                           f"`lab next {run.run_dir} --measured FILE`, or use a new run directory")
        drive = read_drive(run.run_dir / "drive.csv")
        if drive.size != run.reference_n.size:
            raise LabError(f"{run.run_dir / 'drive.csv'}: {drive.size} samples, the reference has {run.reference_n.size}")
        limit = run.stroke_limit_m()
        peaks = {"model": _peak(run.model, drive)}
        for i, corner in enumerate(run.config.robust_models(run.model)):
            peaks[f"corner{i:02d}"] = _peak(corner, drive)
        worst = max(peaks.values())
        reasons = [f"first play at {level:.0%} of the {run.config.name} drive"]
        if level * worst > limit:
            new = 0.999 * limit / worst
            reasons.append(f"level lowered from {level:.0%} to {new:.1%}: at {level:.0%} the drive would reach "
                           f"{100 * level * worst:.2f} cm on {max(peaks, key=peaks.get)} (limit {100 * limit:.2f} cm)")
            level = new
        full = run.model.simulate(np.concatenate([drive, np.zeros(run.n_runout)]))
        info = _write_play(run, 1, level, drive, full.force_n, full.displacement_m,
                           {"source": "offline drive", "model": "nominal", "reasons": reasons,
                            "robust_peak_displacement_m": level * worst})
        write_status(run)
        return info


def _peak(model: ShakerModel, drive_v: np.ndarray) -> float:
    sim, tail = simulate_with_runout(model.linear_twin(), drive_v)
    return max(float(np.max(np.abs(sim.displacement_m))), tail.peak_displacement_m)


def next_play(run_dir: str | Path, measured: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """``lab next``: take the response to the last play and write the next one (see the module docstring)."""
    run = open_run(run_dir, overrides)
    measured = Path(measured)
    with lab_lock(run, "lab next"):
        history = plays(run)
        if not history:
            raise LabError(f"{run.lab_dir}: no plays yet; start with `lab init {run.run_dir}`")
        # Idempotent: the file the last measured play already took answers with what was written then.
        digest = hashlib.sha256(measured.read_bytes()).hexdigest() if measured.is_file() else None
        last = history[-1]
        for info in history:
            if info.get("measured", {}).get("sha256") == digest and digest is not None:
                if info is not last:
                    return {"already": True, "play": info["play"], "next": history[-1]}
                # taken, but the next play was not written (a crash in between): compute it again below
                break
        if "measured" in last and last["measured"].get("sha256") != digest:
            raise LabError(f"play {last['play']} already has its response; its next drive was not written "
                           f"(interrupted?): run `lab next` again with {last['measured'].get('file')}")
        if len(history) >= MAX_PLAYS:
            raise LabError(f"{run.lab_dir}: {MAX_PLAYS} plays is the most one run keeps")
        return _step(run, history, measured)


def _step(run: LabRun, history: list[dict[str, Any]], measured_path: Path) -> dict[str, Any]:
    t_start = time.perf_counter()
    k = history[-1]["play"]
    info = history[-1]
    d = run.play_dir(k)
    level = float(info["level"])
    drive = read_drive(d / "drive.csv")
    n = drive.size
    pred = read_csv(d / "predicted.csv")
    n_total = int(pred["force_n"].size)
    if not measured_path.is_file():
        raise LabError(f"{measured_path}: no such file (the DAQ recording of play {k})")

    # 1-2: read and align
    meas = read_measured(measured_path, run.fs_hz, n, n_total, run.model.params.moving_mass_kg)
    horizon = meas.covered
    pred_f = pred["force_n"][:horizon]
    # 2: check
    src = str(measured_path)
    max_lag = int(round(run.settings.max_lag_s * run.fs_hz))
    search = max(int(round(run.fs_hz)), 4 * max_lag)  # look a second either way: a lag beyond the bound is named
    lag, lag_corr = best_lag_samples(meas.force_n[:n], pred_f[:n], min(search, n // 2))
    corr = float(np.corrcoef(meas.force_n[:n], pred_f[:n])[0, 1]) if np.std(meas.force_n[:n]) > 0 else 0.0
    if not lag_corr >= run.settings.min_correlation:
        raise LabError(f"{src}: correlation with the predicted force of play {k} is {lag_corr:.2f} at best (below "
                       f"lab.min_correlation {run.settings.min_correlation:g}): not the response to this drive?")
    if abs(lag) > max_lag:
        raise LabError(f"{src}: the measured force best matches the prediction {lag / run.fs_hz * 1e3:+.1f} ms "
                       f"shifted (beyond lab.max_lag_s {run.settings.max_lag_s:g} s): check t_s = 0 at the "
                       "drive's first sample")
    t_checks = time.perf_counter()

    # 3: score
    disp_meas = meas.displacement_m
    metrics = score_play(run, level, meas.force_n, disp_meas, n)
    pred_err = float(np.sqrt(np.mean((meas.force_n[:n] - pred_f[:n]) ** 2)) / max(np.sqrt(np.mean(pred_f[:n] ** 2)), 1e-12))
    metrics.update(lag_ms=1e3 * lag / run.fs_hz, lag_correlation=lag_corr, correlation=corr,
                   prediction_error=pred_err, sha256=meas.sha256, file=str(measured_path.resolve()),
                   file_fs_hz=meas.file_fs_hz, resampled=meas.resampled, covered_samples=horizon,
                   displacement_measured=disp_meas is not None)

    # 4: refit from every measured play so far (this one included)
    # The latest REFIT_PLAYS plays (older ones were taken at other levels and add little), starting from
    # the previous refit where there was one.
    # Each earlier play's files are read once, for the refit and (lab.train_network) the network.
    wanted = max(REFIT_PLAYS, NETWORK_PLAYS if run.settings.train_network else 0)
    measured_pairs = [*pairs_before(run, history[:-1], wanted - 1), (_padded(drive, horizon), meas.force_n)]
    pairs = measured_pairs[-REFIT_PLAYS:]
    start = run.model.params
    previous = history[-2].get("measured", {}).get("refit", {}) if len(history) > 1 else {}
    if previous.get("used"):
        start = ShakerParams.from_dict(previous["params"])
    model = run.model
    refit_info: dict[str, Any] = {"used": False}
    if run.settings.refit:
        t_refit = time.perf_counter()
        refit_info = refit(run, pairs, start)
        refit_info["wall_s"] = time.perf_counter() - t_refit
        if refit_info.get("used"):
            model = ShakerModel(ShakerParams.from_dict(refit_info["params"]), fs_hz=run.fs_hz, stroke_mode="ignore")

    # 4b: the network learns the plant from the plays (trainer runs, lab.train_network)
    network_info: dict[str, Any] = {"used": False}
    network_drives = None
    if run.settings.train_network:
        t_net = time.perf_counter()
        network_info = learn_plant(run.run_dir, measured_pairs[-NETWORK_PLAYS:], model, reference_n=run.reference_n,
                                   offset_n=run.offset_n, v_max_v=run.v_max_v, stroke_m=run.stroke_limit_m(),
                                   seed=run.config.seed + k)
        network_drives = network_info.pop("drives", None)
        network_info["wall_s"] = time.perf_counter() - t_net

    # 5: correct, at full level
    t_qp0 = time.perf_counter()
    drive_full = drive / level
    force_full = meas.force_n / level
    if disp_meas is not None:
        disp_full = disp_meas / level
    else:
        disp_full = estimate_displacement(model, _padded(drive_full, horizon), force_full)
    # The gain: halved (down to lab.min_gain) once a play no longer improves the measured error by 5 %.
    gain = float(info.get("gain", run.settings.learning_gain))
    prev = history[-2].get("measured") if len(history) > 1 else None
    if prev is not None and metrics["rmse_full_level_n"] > 0.95 * float(prev["rmse_full_level_n"]):
        gain = max(run.settings.min_gain, 0.5 * gain)
    corr_step = correct(run, model, drive_full, force_full, disp_full, gain)
    t_qp = time.perf_counter() - t_qp0

    # 6: the next level
    limit = run.stroke_limit_m()
    peak_now = float(np.max(np.abs(disp_full))) * level
    stroke = run.model.params.stroke_m
    reasons = []
    if peak_now > stroke:
        new_level = level * 0.9 * limit / peak_now
        reasons.append(f"stroke exceeded in play {k} ({100 * peak_now:.2f} cm > {100 * stroke:g} cm): level lowered "
                       f"to {new_level:.1%}")
    elif pred_err > run.settings.max_prediction_error:
        new_level = level
        reasons.append(f"level held at {level:.0%}: the measured force differs from the prediction by "
                       f"{pred_err:.0%} (above lab.max_prediction_error {run.settings.max_prediction_error:.0%})")
    elif peak_now > limit:
        new_level = level
        reasons.append(f"level held at {level:.0%}: play {k} reached {100 * peak_now:.2f} cm, within the stroke but "
                       f"beyond the planned {100 * limit:.2f} cm")
    else:
        new_level = min(1.0, level + run.settings.max_level_step)
        reasons.append(f"level {'raised to' if new_level > level else 'kept at'} {new_level:.0%}: play {k} confirmed "
                       f"the prediction within {pred_err:.0%} and stayed within the stroke")
    peak_next = float(np.max(np.abs(corr_step.displacement_m)))
    if new_level * peak_next > limit * (1.0 + 1e-6):
        lowered = limit / peak_next
        reasons.append(f"level {new_level:.0%} lowered to {lowered:.1%}: the corrected drive is predicted to reach "
                       f"{100 * peak_next:.2f} cm at 100 % (planned limit {100 * limit:.2f} cm)")
        new_level = lowered
    metrics["step_s"] = (t_checks - t_start) + t_qp
    metrics["qp_s"] = corr_step.qp_s

    # 7: write: this play's measurement first, then the next play (its play.json last)
    atomic_write_bytes(d / f"daq{measured_path.suffix or '.csv'}", meas.raw)
    cols = {"t_s": np.arange(horizon) / run.fs_hz, "force_n": meas.force_n}
    cols["displacement_m" if disp_meas is not None else "estimated_displacement_m"] = (
        disp_meas if disp_meas is not None else disp_full * level)
    atomic_write_csv(d / "measured.csv", cols)
    _write_play_run(run, k, level, drive, meas.force_n[:n], cols[list(cols)[-1]][:n], metrics)
    if network_drives is not None:
        atomic_write_csv(d / NETWORK_DRIVE_NAME, {"t_s": np.arange(network_drives[0].size) / run.fs_hz,
                                                  "voltage_v": network_drives[0],
                                                  "model_only_voltage_v": network_drives[1]})
    from ilc_trainer.outputs import play_verdict  # the two verdicts, worded as every method's

    atomic_write_json(d / "measured.json", dict(metrics, refit=refit_info, network=network_info,
                                                verdict=play_verdict(metrics, run.run_dir)))
    nxt = _write_play(run, k + 1, new_level, corr_step.drive_v, corr_step.force_n, corr_step.displacement_m,
                      {"source": f"correction of play {k}", "model": "refit" if refit_info.get("used") else "nominal",
                       "reasons": reasons, "qp_status": corr_step.status, "gain": gain})
    write_status(run)
    return {"already": False, "play": k, "measured": metrics, "refit": refit_info, "next": nxt}


def pairs_before(run: LabRun, earlier: list[dict[str, Any]], count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The measured ``(drive_v, force_n)`` pairs (drive and covered run-out) of the latest ``count`` earlier plays."""
    pairs = []
    for h in earlier[-count:] if count > 0 else []:
        pd = run.play_dir(h["play"])
        mm = read_csv(pd / "measured.csv")
        pairs.append((_padded(read_drive(pd / "drive.csv"), mm["force_n"].size), np.asarray(mm["force_n"])))
    return pairs


def _padded(drive_v: np.ndarray, n_total: int) -> np.ndarray:
    return np.concatenate([drive_v, np.zeros(max(0, n_total - drive_v.size))])[:n_total]


def _write_play_run(run: LabRun, k: int, level: float, drive: np.ndarray, force: np.ndarray, disp: np.ndarray,
                    metrics: dict[str, Any]) -> None:
    """The play as a run directory (same writer as every method's): config.yaml, metrics.json, CSVs, figures.

    Its figures show the measured force beside the play's prediction (``predicted.csv``); its metrics carry
    the run's capacity verdict, so both verdicts read as in every method's run.
    """
    from ilc_trainer.outputs import RunResult, run_capacity, write_run
    from shaker_env.references import Reference

    ref = Reference(level * run.reference_n, run.fs_hz)
    offset = level * run.offset_n + metrics["offset_n"]
    row = {"iteration": k, "rmse_n": metrics["rmse_n"], "opr_pct": metrics["opr_pct"], "offset_n": offset,
           "wall_s": 0.0}
    extra: dict[str, Any] = {"play": k, "level": level, "measured": True}
    cap = run_capacity(run.run_dir)
    if cap is not None:
        extra["capacity"] = cap
    predicted = np.asarray(read_csv(run.play_dir(k) / "predicted.csv")["force_n"], dtype=float)[:drive.size]
    result = RunResult(method="lab", reference=ref, offset_n=offset, drive_v=drive, force_n=force,
                       displacement_m=disp, history=[row], best_iteration=k, extra=extra,
                       predicted_force_n=predicted if predicted.size == drive.size else None)
    write_run(result, run.config, run.play_dir(k), figures=run.config.output.figures)


# -- status, report, recording ------------------------------------------------------------------
def status_rows(run: LabRun) -> list[dict[str, Any]]:
    """One row per play: level, measured RMSE (at level and scaled to full level), r, e, c, OPR, peaks, lag."""
    rows = []
    for info in plays(run):
        m = info.get("measured", {})
        rows.append({
            "play": info["play"], "level": info["level"], "model": info.get("model", ""),
            "predicted_peak_displacement_m": info.get("predicted_peak_displacement_m"),
            "peak_voltage_v": info.get("peak_voltage_v"),
            "rmse_n": m.get("rmse_n"), "rmse_full_level_n": m.get("rmse_full_level_n"), "r": m.get("r"),
            "e": m.get("e"), "c": m.get("c"), "opr_pct": m.get("opr_pct"),
            "peak_displacement_m": m.get("peak_displacement_m"), "lag_ms": m.get("lag_ms"),
            "prediction_error": m.get("prediction_error"), "reasons": info.get("reasons", []),
        })
    return rows


def write_status(run: LabRun) -> dict[str, Any]:
    """``lab/status.json``, ``lab/report.md``, ``lab/rmse_per_play.png`` and ``lab/lab.rrd`` from the play folders."""
    rows = status_rows(run)
    doc = {"run_dir": str(run.run_dir.resolve()), "experiment": run.config.name, "fs_hz": run.fs_hz,
           "v_max_v": run.v_max_v, "stroke_limit_m": run.stroke_limit_m(), "plays": rows,
           "settings": run.settings.model_dump()}
    atomic_write_json(run.lab_dir / STATUS_NAME, doc)
    atomic_write_text(run.lab_dir / "report.md", report_markdown(run, rows))
    if run.config.output.figures and any(r["rmse_n"] is not None for r in rows):
        _plot_rmse(run, rows)
    if run.config.output.rerun != "off":
        _log_rerun(run, rows)
    return doc


def table(rows: list[dict[str, Any]]) -> str:
    """The plays as a Markdown table."""
    def f(v: Any, spec: str) -> str:
        return "–" if v is None else format(v, spec)

    lines = ["| play | level | model | RMSE (N) | RMSE at 100 % (N) | r | e | c | OPR (%) | peak x (cm) | lag (ms) | predicted peak x (cm) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        px = None if r["peak_displacement_m"] is None else 100 * r["peak_displacement_m"]
        pp = None if r["predicted_peak_displacement_m"] is None else 100 * r["predicted_peak_displacement_m"]
        lines.append(f"| {r['play']} | {r['level']:.0%} | {r['model']} | {f(r['rmse_n'], '.3f')} | "
                     f"{f(r['rmse_full_level_n'], '.3f')} | {f(r['r'], '.3f')} | {f(r['e'], '.3f')} | {f(r['c'], '.3f')} | "
                     f"{f(r['opr_pct'], '.1f')} | {f(px, '.2f')} | {f(r['lag_ms'], '+.1f')} | {f(pp, '.2f')} |")
    return "\n".join(lines)


def report_markdown(run: LabRun, rows: list[dict[str, Any]]) -> str:
    """``lab/report.md``: the plays table, why each level was chosen, and the figure."""
    out = [f"# Lab loop: {run.config.name}", "",
           f"Run: `{run.run_dir}`; drive bound {run.v_max_v:g} V; planned stroke {100 * run.stroke_limit_m():.2f} cm "
           f"of +-{100 * run.model.params.stroke_m:g} cm. Measured RMSE against the reference at the play's level "
           "(offset least-squares); 'at 100 %' divides by the level.", "", table(rows), "", "## Why each level", ""]
    for r in rows:
        out += [f"- play {r['play']}: " + "; ".join(r["reasons"])]
    if (run.lab_dir / "rmse_per_play.png").exists():
        out += ["", "![RMSE per play](rmse_per_play.png)"]
    nxt = [r for r in rows if r["rmse_n"] is None]
    if nxt:
        out += ["", f"Next: play `{run.play_dir(nxt[0]['play']) / 'drive.csv'}`, then "
                f"`python -m ilc_trainer lab next {run.run_dir} --measured DAQ.csv`."]
    return "\n".join(out) + "\n"


def _plot_rmse(run: LabRun, rows: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from shaker_env.io import atomic_write_png

    done = [r for r in rows if r["rmse_n"] is not None]
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)  # constrained: no label clipped
    ax.plot([r["play"] for r in done], [r["rmse_full_level_n"] for r in done], "o-", label="measured, scaled to 100 %")
    ax.plot([r["play"] for r in done], [r["rmse_n"] for r in done], "s--", label="measured at the play's level")
    # The floor: the current model's optimum (and the plant's, when simulated), where the rows carry it.
    for key, label, style in (("model_optimum_rmse_n", "optimum of the current model", "k-."),
                              ("plant_optimum_rmse_n", "optimum of the plant", "g:")):
        points = [(r["play"], r[key]) for r in done if r.get(key) is not None]
        if points:
            latest = points[-1][1]
            ax.axhline(latest, color=style[0], ls=style[1:], lw=1.2, label=f"{label}: {latest:.3g} N")
    ax.set_xlabel("play number (each measured DAQ recording)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("RMSE (N)")
    ax.set_title(f"{run.config.name}: lab loop")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    atomic_write_png(run.lab_dir / "rmse_per_play.png", fig)
    plt.close(fig)


def _log_rerun(run: LabRun, rows: list[dict[str, Any]]) -> None:
    """``lab/lab.rrd``: every measured play on a ``play`` timeline (rebuilt from the play folders)."""
    import yaml

    from ilc_trainer.rerun_log import RerunLogger

    logger = RerunLogger(run.lab_dir, "save", name=f"{run.config.name} (lab)",
                         config_yaml=yaml.safe_dump(run.config.to_dict(), sort_keys=False), v_max=run.v_max_v,
                         stroke_m=run.model.params.stroke_m, rrd_name="lab.rrd", timeline="play")
    best = math.inf
    with logger:
        for r in rows:
            if r["rmse_n"] is None:
                continue
            d = run.play_dir(r["play"])
            force = read_csv(d / "force.csv")
            drive = read_drive(d / "drive.csv")
            best = min(best, r["rmse_n"])
            logger.log_iteration(r["play"], rmse_n=r["rmse_n"], opr_pct=r["opr_pct"], best_rmse_n=best,
                                 reference_n=force["reference_n"], simulated_n=force["simulated_n"], drive_v=drive,
                                 displacement_m=force["displacement_m"], fs_hz=run.fs_hz)


def status(run_dir: str | Path) -> dict[str, Any]:
    """``lab status``: the plays table (and ``status.json`` rewritten from the play folders)."""
    run = open_run(run_dir)
    if not run.lab_dir.is_dir():
        raise LabError(f"{run.run_dir}: no lab folder yet; start with `lab init {run.run_dir}`")
    return write_status(run)



# -- the same loop against a simulated plant -----------------------------------------------------
def shift_rmse_n(target_n: np.ndarray, force_n: np.ndarray, max_shift: int) -> tuple[float, int]:
    """The RMSE of ``force_n`` against ``target_n`` (offset least-squares) at the best pure time shift."""
    best = (math.inf, 0)
    n = target_n.size
    for s in range(-max_shift, max_shift + 1):
        f = np.roll(force_n, -s)
        if s > 0:
            f[n - s:] = 0.0
        elif s < 0:
            f[:-s] = 0.0
        e = f - target_n
        e = e - e.mean()
        value = float(np.sqrt(np.mean(e**2)))
        if value < best[0]:
            best = (value, s)
    return best


def plant_optimum_rmse_n(run: LabRun, plant: Any) -> float:
    """The plant's own constrained optimum (its full dynamics, the loop's stroke margin), N."""
    from shaker_env.qp import solve_optimal

    limits = ShakerModel(run.model.params, fs_hz=run.fs_hz, stroke_mode="ignore")
    sol = solve_optimal(limits, run.target_n, v_max_v=run.v_max_v, stroke_m=run.stroke_limit_m(),
                        system=plant.dynamics)
    return sol.rmse_n


def simulate(run_dir: str | Path, plant: Any, n_plays: int, *, level: float | None = None,
             progress: bool = True, judge: bool = True) -> list[dict[str, Any]]:
    """Run ``lab init`` and ``lab next`` against ``plant`` for ``n_plays`` plays, through the files.

    Each play's drive is read from its ``drive.csv`` (as a DAQ would play it), the plant's measurement
    is written as ``playNN/daq.csv`` in the DAQ format, and ``lab next`` reads it from there. With
    ``judge`` each row also holds the plant's noise-free response: ``plant_rmse_n`` (scaled to full
    level, best pure time shift), its ratio to the plant's own optimum and the peak displacement.
    """
    from tqdm.auto import tqdm

    run = open_run(run_dir)
    if not plays(run):
        init(run_dir, level=level)
    optimum = plant_optimum_rmse_n(run, plant) if judge else None
    rows = []
    max_shift = int(round(run.settings.max_lag_s * run.fs_hz))
    for _ in tqdm(range(n_plays), desc=f"lab simulate {run.config.name}", disable=not progress):
        info = plays(run)[-1]
        d = run.play_dir(info["play"])
        drive = read_drive(d / "drive.csv")
        meas = plant.play(drive)
        daq = d.parent / f"daq_play{info['play']:02d}.csv"
        atomic_write_csv(daq, meas.columns(moving_mass_kg=run.model.params.moving_mass_kg))
        row: dict[str, Any] = {"play": info["play"], "level": info["level"]}
        if judge:
            clean = plant.response(drive)
            n = drive.size
            rm, shift = shift_rmse_n(info["level"] * run.target_n, clean.force_n[:n], max_shift)
            row.update(plant_rmse_n=rm / info["level"], plant_optimum_rmse_n=optimum,
                       ratio=(rm / info["level"]) / optimum if optimum else None, shift_samples=shift,
                       plant_peak_displacement_m=float(np.max(np.abs(clean.displacement_m))),
                       stroke_exceeded=bool(np.max(np.abs(clean.displacement_m)) > plant.params.stroke_m))
        result = next_play(run_dir, daq)
        row.update(measured_rmse_n=result["measured"]["rmse_n"], step_s=result["measured"]["step_s"],
                   refit_used=bool(result["refit"].get("used")), next_level=result["next"]["level"])
        if judge and (d / NETWORK_DRIVE_NAME).is_file():  # the network's drives, played on the plant (not a play)
            nd = read_csv(d / NETWORK_DRIVE_NAME)
            for key, col in (("network", "voltage_v"), ("network_model_only", "model_only_voltage_v")):
                rm_net, _ = shift_rmse_n(run.target_n, plant.response(np.asarray(nd[col])).force_n[:nd[col].size], max_shift)
                row[f"{key}_plant_rmse_n"] = rm_net
                row[f"{key}_ratio"] = rm_net / optimum if optimum else None
        rows.append(row)
    if judge:
        atomic_write_json(run.lab_dir / "simulated.json", {"plant_optimum_rmse_n": optimum, "plays": rows,
                                                           "plant": {"params": plant.params.to_dict(),
                                                                     "base": None if plant.base is None else
                                                                     vars(plant.base)}})
    return rows
