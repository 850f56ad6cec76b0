"""System identification (Section 3 of the paper): fit Eq. (1) to a white-noise shaker test.

Workflow (Table 3, first step)::

    python -m shaker_env.identify --input test.csv --out shaker.yaml [--plot frf.png]
    python -m shaker_env.identify --simulate --duration 600 --noise 0.02 --out test.csv

The test file is a CSV with a header row and the columns ``t_s,voltage_v,acceleration_m_s2``
(or ``force_n`` instead of the acceleration; extra columns are ignored): the drive voltage and
the moving-mass acceleration, sampled together at a uniform rate. The force is moving mass x
acceleration, so with an acceleration column the FRF in N/V uses the given moving mass.

Method
------
1. :func:`estimate_frf`: H1 estimator ``H = P_vF / P_vv`` with Welch averaging (Blackman window,
   50 % overlap; the paper's 60 000-point window by default) and the coherence, keeping the band
   ``f_min_hz`` (the accelerometer's lower limit, 0.16 Hz) to ``f_max_hz`` (50 Hz) where the drive
   has power (bins more than 20 dB below the drive's peak PSD are not measured, only noise and
   distortion are there). On simulated 10-minute tests with 2 % sensor noise the paper's window
   (19 averages) recovers every parameter to within 0.05 %; shorter windows add leakage bias at
   the resonance (xi_A: +0.08 % at 16 384 points, +0.4 % at 8 192, +1.3 % at 4 096), so the paper's
   window is the default.
2. :func:`fit_params`: nonlinear least squares (``scipy.optimize.least_squares``) of
   ``log(H_model / H)`` -- the log-magnitude error and the phase error -- each bin weighted by
   the inverse of its H1 random error, ``sqrt(2 n_avg gamma^2 / (1 - gamma^2))`` (Bendat &
   Piersol, with the coherence bias-corrected for the number of averages). The model is the
   project's one discretisation, ``ShakerModel(params).frequency_response`` (Eq. (1)
   ZOH-discretised, with the model's sample convention), times a pure delay that is estimated too
   (see below). Starting values come from a linear (Levy / Sanathanan-Koerner) fit of
   the third-order denominator to the data. Standard errors come from the Jacobian at the solution
   and the residual variance, inflated by the Blackman window's bin-correlation factor
   ``N sum(w^4) / (sum(w^2))^2`` (about 2.35) because neighbouring Welch bins are not independent,
   and widened (never narrowed) to a Newey-West estimate from the residual's own correlation across
   bins (:func:`_hac_covariance`): a misfit Eq. (1) cannot remove leaves a smooth residual, and the
   textbook error then understates how far the fit can be off. ``tests/test_identify.py`` checks the
   reported 1-sigma against the spread of 20 seeded 2048 Hz tests.
3. :func:`identify` also checks the test against the fitted *linear* model in the time domain and
   warns (:class:`DistortionWarning`) about stroke exceedance, end-stop impacts, low coherence, an
   unexcited band and an unexpected delay. With impacts the fit is H1's best linear approximation:
   a minute of white noise hitting the stops 15-70 times gave errors up to about 4 %.

Why the discrete model and the delay: at 1 kHz the model's sample convention (``force_n[i]`` is read
at the end of the interval in which ``V[i]`` is held) is a half-sample phase lead over the analytic
Eq. (1), 9 degrees at 50 Hz; fitting the analytic G_A(s) to such data biases xi_A by about 10 %.
A DAQ that writes and reads on the same clock records the acceleration one sample *after* that
convention (the row of ``V[k]`` holds the response to ``V[..k-1]``): ignoring that one sample biases
xi_A by about 25 %. The fitted delay (in samples, relative to the model's convention) is therefore
part of the fit: about 1 for simultaneously sampled columns (which is what the model's convention
describes, so nothing is lost), about 0 for columns already aligned to the model's convention;
anything else is a dead time that Eq. (1) and ``ShakerModel`` do not represent, and is warned about.

The simulated test (:func:`simulate_test`) is written the way a DAQ records it (each row's values at
the row's time, so its fitted delay is 1 sample). Its default drive is i.i.d. uniform white noise
within +-v_limit_v (+-5 V) at the sampling rate: for the paper's parameters (25 % amplifier gain)
the linear model then stays within about +-13 mm over 10 minutes, well inside the +-80 mm stroke,
because the power spread up to the Nyquist frequency barely excites the 2.4 Hz suspension. Only a
drive band-limited to the resonance (``bandwidth_hz`` about 3 Hz: peaks of about 85 mm in 10
minutes), a larger amplifier gain or a shorter stroke reaches the end stops.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize, signal

from shaker_env.daq import unit_hint
from shaker_env.io import atomic_write_csv, atomic_write_json, atomic_write_png
from shaker_env.model import ShakerModel
from shaker_env.params import ShakerParams

#: the paper's window is 60 000 samples at 1 kHz; other rates keep its 60 s length
DEFAULT_SEGMENT_S = 60.0
#: accelerometer's lower frequency limit (MMF IEPE sensors in the paper), Hz
DEFAULT_F_MIN_HZ = 0.16
#: upper end of the fitted band: GRF content and the validity of the 3rd-order Eq. (1), Hz
DEFAULT_F_MAX_HZ = 50.0
#: bins where the drive PSD is this far below its peak are not fitted, dB
DEFAULT_MIN_DRIVE_DB = -20.0
#: fewer Welch averages give a meaningless coherence (it is identically 1 for one average)
MIN_AVERAGES = 3
#: least number of frequency bins in the fitted band (4 parameters and a delay)
MIN_BINS = 10
#: a signal with more than this fraction of its samples at its extremes is treated as clipped
MAX_SATURATED_FRACTION = 0.01
#: residual samples beyond this many robust standard deviations count as impacts
IMPACT_SIGMA = 8.0
#: warn when the median coherence in the band where the shaker is effective is below this
MIN_COHERENCE = 0.8
#: the fitted delay's lower bound, samples (model-aligned data: 0, continuous-time 0.5, a DAQ 1, with slack)
DELAY_MIN_SAMPLES = -1.0
#: the longest DAQ latency fitted beyond the one sample of simultaneous sampling, s
MAX_FIT_LATENCY_S = 0.02


def delay_bounds_samples(fs_hz: float) -> tuple[float, float]:
    """The fitted delay's range at ``fs_hz``: ``DELAY_MIN_SAMPLES`` to 1 sample plus :data:`MAX_FIT_LATENCY_S`."""
    return DELAY_MIN_SAMPLES, 1.0 + MAX_FIT_LATENCY_S * fs_hz


def latency_from_delay(delay_samples: float, fs_hz: float) -> float:
    """``ShakerParams.latency_s`` from a fitted delay: the dead time beyond one sample (simultaneous sampling), s."""
    return max(0.0, float(delay_samples) - 1.0) / fs_hz

#: a fit whose reduced chi-square is below this needs no further starts
GOOD_CHI2 = 5.0

RESPONSE_COLUMNS = ("acceleration_m_s2", "force_n")
REQUIRED_COLUMNS = ("t_s", "voltage_v")
#: what a test file must hold (:func:`shaker_env.daq.read`'s ``needs``): the columns above and one response
TEST_NEEDS: tuple[tuple[tuple[str, ...], ...], ...] = (tuple(((c,),) for c in REQUIRED_COLUMNS)
                                                       + (tuple((c,) for c in RESPONSE_COLUMNS),))
PARAM_NAMES = ("k_a_n_per_v", "omega_a_rad_s", "xi_a", "epsilon_rad_s")


class IdentificationError(ValueError):
    """The test data cannot give a trustworthy fit; the message names the file, column or row."""


class DistortionWarning(UserWarning):
    """The test departs from what the fit assumes (end-stop impacts, stroke, low coherence, dead time,
    a drive that does not excite the band)."""


# -- test records --------------------------------------------------------------------------------
@dataclass
class ShakerTestRecord:
    """A white-noise shaker test: drive and measured force at a uniform rate.

    Attributes:
        t_s: sample times, s.
        voltage_v: drive voltage, V.
        force_n: measured inertial force (moving mass x acceleration, or the ``force_n`` column), N.
        fs_hz: sampling rate from the time column, Hz.
        source: where it came from (file path or ``"<arrays>"``), for messages.
        response_column: the column the force came from (``acceleration_m_s2`` or ``force_n``).
        moving_mass_kg: the mass used to convert acceleration to force, kg.
        reading: how the file was read (:attr:`shaker_env.daq.DaqRecording.description`; {} for arrays).
    """

    t_s: np.ndarray
    voltage_v: np.ndarray
    force_n: np.ndarray
    fs_hz: float
    source: str = "<arrays>"
    response_column: str = "force_n"
    moving_mass_kg: float = ShakerParams.moving_mass_kg
    reading: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Record length, s."""
        return self.voltage_v.size / self.fs_hz


def _check_signal(values: np.ndarray, name: str, source: str, unit: str, line_of: Any = None) -> None:
    """Reject non-finite, constant or clipped signals with a message naming ``source`` and ``name``.

    ``line_of(i)`` maps a sample index to a file line for messages (``None``: report the sample).
    """
    where = (lambda i: f"line {line_of(i)}") if line_of is not None else (lambda i: f"sample {i}")
    bad = ~np.isfinite(values)
    if bad.any():
        first = int(np.argmax(bad))
        raise IdentificationError(
            f"{source}: column '{name}' has {int(bad.sum())} NaN or infinite value(s), first at {where(first)}; "
            "remove or repair those rows (no gaps are interpolated for an identification test)")
    lo, hi = float(values.min()), float(values.max())
    if hi - lo <= 1e-12 * max(1.0, abs(hi), abs(lo)):
        raise IdentificationError(
            f"{source}: column '{name}' is constant ({lo:g} {unit} in all {values.size} samples); "
            "an identification test needs a white-noise drive and the measured response")
    tol = 1e-6 * (hi - lo)
    at_rail = (values >= hi - tol) | (values <= lo + tol)
    frac = float(at_rail.mean())
    if frac > MAX_SATURATED_FRACTION:
        first = int(np.argmax(at_rail))
        raise IdentificationError(
            f"{source}: column '{name}' looks saturated (clipped): {100 * frac:.1f} % of the samples sit at its "
            f"extremes {lo:g} / {hi:g} {unit}, first at {where(first)}; a clipped drive or sensor breaks the "
            f"linear FRF estimate (at most {100 * MAX_SATURATED_FRACTION:g} % allowed): lower the test level")


def read_test(path: str | Path, moving_mass_kg: float = ShakerParams.moving_mass_kg,
              daq_spec: Any = None) -> ShakerTestRecord:
    """Read a test file (``t_s,voltage_v,acceleration_m_s2`` or ``...,force_n``), validating it.

    Read by :func:`shaker_env.daq.read`: CSV/TSV in any common dialect, TDMS or .mat, units in the
    header (``Acc [g]``), a lab's names, units and sensitivities in ``daq_spec`` (the ``daq:`` block);
    the rate is the row count over the span, checked against every step. With both response columns
    the acceleration (the measured quantity) is used. Lines starting with ``#`` are comments. A signal
    with more than 1 % of its samples at its extremes counts as clipped (so a binary, PRBS-like drive
    is refused: use random noise with a continuous distribution). Raises :class:`IdentificationError`
    naming the file, column and line for a missing column, an unparsable or non-finite value, a
    non-uniform time column, or a constant or clipped signal; ``FileNotFoundError`` if the file does
    not exist.
    """
    from shaker_env import daq

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: test file not found")
    if path.is_dir():
        raise IdentificationError(f"{path}: is a directory, expected a CSV test file")
    if not (math.isfinite(moving_mass_kg) and moving_mass_kg > 0):
        raise IdentificationError(f"moving_mass_kg: expected a positive mass, got {moving_mass_kg!r}")
    try:
        rec = daq.read(path, daq_spec, needs=TEST_NEEDS)
        daq.check_rate(rec)
    except daq.DaqFileError as exc:
        raise IdentificationError(str(exc)) from None
    found = [c["column"] for c in rec.description["columns"].values()] + list(rec.description["ignored"])
    missing = [c for c in REQUIRED_COLUMNS if c not in rec]
    response = next((c for c in RESPONSE_COLUMNS if c in rec), None)
    if missing or response is None:
        need = missing + ([] if response else ["acceleration_m_s2 (or force_n)"])
        raise IdentificationError(
            f"{path}: missing column(s) {', '.join(need)}; found {found}; expected a header "
            "t_s,voltage_v,acceleration_m_s2 (or t_s,voltage_v,force_n; units in brackets, e.g. 'Acc [g]')")
    t_s, volts, resp = rec["t_s"], rec["voltage_v"], rec[response]
    unit = "m/s^2" if response == "acceleration_m_s2" else "N"
    _check_signal(volts, "voltage_v", str(path), "V", rec.line_of)
    _check_signal(resp, response, str(path), unit, rec.line_of)
    force = resp * moving_mass_kg if response == "acceleration_m_s2" else resp
    return ShakerTestRecord(t_s=t_s, voltage_v=volts, force_n=force, fs_hz=rec.fs_hz, source=str(path),
                            response_column=response, moving_mass_kg=float(moving_mass_kg),
                            reading=rec.description)


# -- FRF estimation ------------------------------------------------------------------------------
@dataclass
class FRFEstimate:
    """Experimental FRF from voltage to force (H1 estimator) in the fitted band.

    Attributes:
        freqs_hz: bin frequencies within ``[f_min_hz, f_max_hz]``, Hz.
        h_n_per_v: complex FRF ``P_vF / P_vv``, N/V.
        coherence: magnitude-squared coherence ``|P_vF|^2 / (P_vv P_FF)`` (0..1).
        fs_hz: sampling rate, Hz.
        segment_samples: Welch segment (Blackman window) length, samples.
        n_averages: number of Welch segments averaged (50 % overlap).
        f_min_hz, f_max_hz: the band kept, Hz.
        window: the window name (``"blackman"``).
        n_unexcited_bins: bins of ``[f_min_hz, f_max_hz]`` dropped because the drive hardly excites
            them (its smoothed PSD more than ``min_drive_db`` below its peak there).
    """

    freqs_hz: np.ndarray
    h_n_per_v: np.ndarray
    coherence: np.ndarray
    fs_hz: float
    segment_samples: int
    n_averages: int
    f_min_hz: float
    f_max_hz: float
    window: str = "blackman"
    n_unexcited_bins: int = 0

    @property
    def bin_correlation(self) -> float:
        """Variance inflation from correlated neighbouring bins, ``N sum(w^4) / (sum(w^2))^2``."""
        w = signal.get_window(self.window, self.segment_samples)
        return float(self.segment_samples * np.sum(w**4) / np.sum(w**2) ** 2)


def default_segment_samples(fs_hz: float) -> int:
    """The paper's window, 60 000 samples at 1 kHz (60 s), at any rate."""
    return round(DEFAULT_SEGMENT_S * fs_hz)


def n_welch_averages(n_samples: int, segment_samples: int) -> int:
    """Number of Welch segments of ``segment_samples`` with 50 % overlap in ``n_samples``."""
    step = segment_samples - segment_samples // 2
    return 0 if n_samples < segment_samples else 1 + (n_samples - segment_samples) // step


def estimate_frf(
    voltage_v: np.ndarray,
    force_n: np.ndarray,
    fs_hz: float,
    segment_samples: int | None = None,
    f_min_hz: float = DEFAULT_F_MIN_HZ,
    f_max_hz: float = DEFAULT_F_MAX_HZ,
    source: str = "input",
    min_drive_db: float = DEFAULT_MIN_DRIVE_DB,
) -> FRFEstimate:
    """H1 FRF estimate and coherence from a drive and the measured force (Welch, Blackman, 50 %).

    Args:
        voltage_v: drive voltage, V, shape ``(n,)``.
        force_n: measured force at the same samples, N.
        fs_hz: sampling rate, Hz.
        segment_samples: Welch segment length (default: 60 s, the paper's 60 000 points at 1 kHz).
        f_min_hz: bins below this are dropped (accelerometer's lower limit), Hz.
        f_max_hz: bins above this are dropped, Hz (clipped to the Nyquist frequency).
        source: name used in error messages (e.g. the file).
        min_drive_db: bins where the drive's PSD (median-smoothed over 11 bins) is more than this
            many dB below its peak in the band are dropped: an FRF is only measured where the drive
            has power, elsewhere noise and nonlinear distortion dominate H1.

    Raises:
        IdentificationError: non-finite, constant or clipped signals, mismatched lengths, a record
            too short for ``MIN_AVERAGES`` segments, or fewer than ``MIN_BINS`` bins in the band.
    """
    volts = np.asarray(voltage_v, dtype=float)
    force = np.asarray(force_n, dtype=float)
    if volts.ndim != 1 or force.shape != volts.shape:
        raise IdentificationError(
            f"{source}: voltage and force must be 1-D arrays of equal length, got {volts.shape} and {force.shape}")
    if not (math.isfinite(fs_hz) and fs_hz > 0):
        raise IdentificationError(f"{source}: fs_hz must be a positive sampling rate, got {fs_hz!r}")
    _check_signal(volts, "voltage_v", source, "V")
    _check_signal(force, "force_n", source, "N")
    nperseg = default_segment_samples(fs_hz) if segment_samples is None else int(segment_samples)
    if nperseg < 16:
        raise IdentificationError(f"{source}: segment_samples must be at least 16, got {segment_samples!r}")
    n = volts.size
    n_avg = n_welch_averages(n, nperseg)
    if n_avg < MIN_AVERAGES:
        need = nperseg + (MIN_AVERAGES - 1) * (nperseg - nperseg // 2)
        max_seg = int(2 * n / (MIN_AVERAGES + 1))
        raise IdentificationError(
            f"{source}: record too short for the requested window: {n} samples ({n / fs_hz:.1f} s at "
            f"{fs_hz:g} Hz) give {n_avg} Welch average(s) of segment_samples={nperseg}; at least "
            f"{MIN_AVERAGES} are needed ({need} samples = {need / fs_hz:.1f} s). Record longer or use a "
            f"segment of at most {max_seg} samples (coarser frequency resolution)")
    f_max = min(float(f_max_hz), fs_hz / 2)
    if not (0 <= f_min_hz < f_max):
        raise IdentificationError(f"{source}: need 0 <= f_min_hz < f_max_hz, got {f_min_hz!r} and {f_max_hz!r}")
    kw: dict[str, Any] = {"fs": fs_hz, "window": "blackman", "nperseg": nperseg, "noverlap": nperseg // 2,
                          "detrend": "constant"}
    freqs, p_vv = signal.welch(volts, **kw)
    _, p_ff = signal.welch(force, **kw)
    _, p_vf = signal.csd(volts, force, **kw)
    band = (freqs >= f_min_hz) & (freqs <= f_max) & (freqs > 0)
    if band.sum() < MIN_BINS:
        raise IdentificationError(
            f"{source}: only {int(band.sum())} frequency bin(s) between {f_min_hz:g} and {f_max:g} Hz with "
            f"segment_samples={nperseg} (resolution {fs_hz / nperseg:g} Hz); need {MIN_BINS}: use a longer segment")
    n_band = int(band.sum())
    smooth = signal.medfilt(p_vv, 11)
    band &= smooth >= smooth[band].max() * 10.0 ** (min_drive_db / 10.0)
    band &= p_vv > 0
    if band.sum() < MIN_BINS:
        raise IdentificationError(
            f"{source}: the drive excites only {int(band.sum())} bin(s) between {f_min_hz:g} and {f_max:g} Hz (within "
            f"{-min_drive_db:g} dB of its peak PSD); need {MIN_BINS}: use a white-noise drive over the band")
    # Coherence from the spectra already computed (what scipy.signal.coherence would recompute).
    coh = np.abs(p_vf[band]) ** 2 / (p_vv[band] * p_ff[band])
    return FRFEstimate(freqs_hz=freqs[band], h_n_per_v=p_vf[band] / p_vv[band], coherence=np.clip(coh, 0.0, 1.0),
                       fs_hz=float(fs_hz), segment_samples=nperseg, n_averages=n_avg, f_min_hz=float(f_min_hz),
                       f_max_hz=f_max, n_unexcited_bins=n_band - int(band.sum()))


# -- fitting -------------------------------------------------------------------------------------
@dataclass
class FitResult:
    """Eq. (1) fitted to an FRF.

    Attributes:
        params: the fitted ``ShakerParams`` (mass, stroke and v_limit as given to :func:`fit_params`).
        std_errors: 1-sigma standard errors of ``k_a_n_per_v``, ``omega_a_rad_s``, ``xi_a``,
            ``epsilon_rad_s`` (same units) and ``delay_samples`` (0 when the delay was held fixed).
        correlation: correlation matrix of the fitted quantities, in the order of ``fitted_names``.
        fitted_names: names of the fitted quantities.
        delay_samples: delay of the measured force relative to the model's sample convention,
            samples (1 for simultaneously sampled columns, 0 for columns aligned to the model).
        delay_fitted: whether the delay was estimated (else held at ``delay_samples``).
        residual: RMS of ``|log(H_fit / H)|`` over the band with the fit's weights (so bins the
            drive or the sensor hardly resolve count little); 0.01 ~ 1 % in magnitude / 0.01 rad.
        reduced_chi2: weighted sum of squares per degree of freedom (about 1 when the model explains
            the FRF to within its random error; much larger means model error or distortion).
        n_bins: number of frequency bins fitted.
        nfev: residual evaluations (all starts together).
        success: whether the solver reported convergence.
        message: the solver's message.
        initial: the starting values of the best start.
    """

    params: ShakerParams
    std_errors: dict[str, float]
    correlation: np.ndarray
    fitted_names: tuple[str, ...]
    delay_samples: float
    delay_fitted: bool
    residual: float
    reduced_chi2: float
    n_bins: int
    nfev: int
    success: bool
    message: str
    initial: ShakerParams

    def relative_errors(self) -> dict[str, float]:
        """Standard errors relative to the fitted values (the four Eq. (1) parameters)."""
        return {k: self.std_errors[k] / getattr(self.params, k) for k in PARAM_NAMES}

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON reports."""
        return {
            "params": self.params.to_dict(),
            "std_errors": dict(self.std_errors),
            "relative_std_errors": self.relative_errors(),
            "delay_samples": self.delay_samples,
            "delay_fitted": self.delay_fitted,
            "correlation": {"names": list(self.fitted_names), "matrix": np.asarray(self.correlation).tolist()},
            "residual_rms_log": self.residual,
            "reduced_chi2": self.reduced_chi2,
            "n_bins": self.n_bins,
            "nfev": self.nfev,
            "success": self.success,
            "message": self.message,
            "initial": {k: getattr(self.initial, k) for k in PARAM_NAMES},
        }


def model_frf(params: ShakerParams, freqs_hz: np.ndarray, fs_hz: float, delay_samples: float = 0.0) -> np.ndarray:
    """The model's force FRF (N/V) at ``freqs_hz``: ``ShakerModel.frequency_response`` times a delay."""
    h = ShakerModel(params, fs_hz=fs_hz, stroke_mode="ignore").frequency_response(freqs_hz)
    return h * np.exp(-2j * np.pi * np.asarray(freqs_hz) * delay_samples / fs_hz)


def _weights(frf: FRFEstimate) -> np.ndarray:
    """Inverse H1 random error per bin: sqrt(2 n_avg gamma^2 / (1 - gamma^2)).

    The coherence estimate is biased up by about ``(1 - gamma^2) / n_avg`` (it is ``1 / n_avg``, not
    0, for unrelated signals), which would give bins the drive does not excite a real weight with
    few averages; the weights use the first-order bias-corrected ``(n gamma^2 - 1) / (n - 1)``.
    """
    n = frf.n_averages
    g = (n * frf.coherence - 1.0) / (n - 1.0)
    g = np.clip(g, 1e-6, 1.0 - 1e-12)
    return np.sqrt(2.0 * n * g / (1.0 - g))


def _levy_start(frf: FRFEstimate, weights: np.ndarray, delay_samples: float) -> np.ndarray | None:
    """Linear (Levy, then Sanathanan-Koerner iterated) fit of K s^2 / (s^3 + a2 s^2 + a1 s + a0).

    Returns log starting values ``[K, omega, xi, eps]`` or ``None`` if the poles are not one real
    and one stable complex pair.
    """
    f = frf.freqs_hz
    s = 2j * np.pi * f
    # Undo the assumed delay and the ZOH half-sample lead, so the data look like the analytic Eq. (1).
    h = frf.h_n_per_v * np.exp(2j * np.pi * f * delay_samples / frf.fs_hz) * np.exp(-1j * np.pi * f / frf.fs_hz)
    denom_prev = s**3
    x = None
    for _ in range(4):
        row_w = weights / np.abs(h * denom_prev)
        a = np.column_stack([h * s**2, h * s, h, -(s**2)]) * row_w[:, None]
        b = -h * s**3 * row_w
        a_ri = np.vstack([a.real, a.imag])
        b_ri = np.concatenate([b.real, b.imag])
        scale = np.linalg.norm(a_ri, axis=0)
        if not np.all(scale > 0):
            return None
        x = np.linalg.lstsq(a_ri / scale, b_ri, rcond=None)[0] / scale
        denom_prev = s**3 + x[0] * s**2 + x[1] * s + x[2]
    assert x is not None
    roots = np.roots([1.0, x[0], x[1], x[2]])
    real = roots[np.abs(roots.imag) < 1e-9 * np.abs(roots)]
    cplx = roots[roots.imag > 0]
    if len(real) != 1 or len(cplx) != 1 or real[0].real >= 0 or cplx[0].real >= 0 or x[3] <= 0:
        return None
    omega = abs(cplx[0])
    return np.log([x[3], omega, -cplx[0].real / omega, -real[0].real])


def _heuristic_start(frf: FRFEstimate) -> np.ndarray:
    """Rough start: resonance at the magnitude peak, xi 0.3, eps 4 omega, K matched in log-mean."""
    f = frf.freqs_hz
    smooth = np.convolve(np.abs(frf.h_n_per_v), np.ones(5) / 5, mode="same")
    omega = 2 * np.pi * f[int(np.argmax(smooth))]
    shape = ShakerParams(k_a_n_per_v=1.0, omega_a_rad_s=omega, xi_a=0.3, epsilon_rad_s=4 * omega)
    ratio = np.log(np.abs(frf.h_n_per_v)) - np.log(np.abs(shape.transfer_function(2j * np.pi * f)))
    return np.log([math.exp(float(np.median(ratio))), omega, 0.3, 4 * omega])


def fit_params(
    frf: FRFEstimate,
    moving_mass_kg: float = ShakerParams.moving_mass_kg,
    stroke_m: float = ShakerParams.stroke_m,
    v_limit_v: float = ShakerParams.v_limit_v,
    delay_samples: float | None = None,
) -> FitResult:
    """Fit K_A, omega_A, xi_A and epsilon of Eq. (1) (and the delay) to an H1 FRF.

    Nonlinear least squares on ``log(H_model / H)`` (real part: log-magnitude error, imaginary part:
    phase error) weighted by the inverse H1 random error of each bin; parameters are fitted as
    logarithms (so they stay positive) from several starts (a linear Levy fit of the data and a
    peak-based guess, each at delay 0 and 1 sample); the best is kept.

    Args:
        frf: the experimental FRF (:func:`estimate_frf`).
        moving_mass_kg, stroke_m, v_limit_v: copied into the returned params (the FRF does not
            determine them).
        delay_samples: ``None`` estimates the delay; a number holds it fixed.

    Raises:
        IdentificationError: if no start converges to finite parameters.
    """
    fs = frf.fs_hz
    f = frf.freqs_hz
    h = frf.h_n_per_v
    wts = _weights(frf)
    fit_delay = delay_samples is None
    extras = {"moving_mass_kg": moving_mass_kg, "stroke_m": stroke_m, "v_limit_v": v_limit_v}

    def unpack(theta: np.ndarray) -> tuple[ShakerParams, float]:
        k, w, xi, eps = np.exp(theta[:4])
        p = ShakerParams(k_a_n_per_v=k, omega_a_rad_s=w, xi_a=xi, epsilon_rad_s=eps, **extras)
        return p, (float(theta[4]) if fit_delay else float(delay_samples))  # type: ignore[arg-type]

    def residuals(theta: np.ndarray) -> np.ndarray:
        p, d = unpack(theta)
        err = np.log(model_frf(p, f, fs, d) / h)
        return np.concatenate([wts * err.real, wts * err.imag])

    # Bounds keep the model constructible (finite, positive) whatever the solver tries.
    lo = [math.log(1e-6), math.log(1e-3), math.log(1e-4), math.log(1e-3)]
    hi = [math.log(1e9), math.log(np.pi * fs), math.log(100.0), math.log(100 * np.pi * fs)]
    bounds = delay_bounds_samples(fs)
    if fit_delay:
        lo, hi = lo + [bounds[0]], hi + [bounds[1]]
    starts = []
    # Every whole-sample delay in range is a start: the phase of a longer latency wraps, so a descent
    # from 0 or 1 sample would stop in the nearest local minimum.
    delay_starts = tuple(float(d) for d in range(0, int(bounds[1]) + 1)) if fit_delay else (float(delay_samples),)
    for d0 in delay_starts:  # type: ignore[arg-type]
        for guess in (_levy_start(frf, wts, d0), _heuristic_start(frf)):
            if guess is not None:
                guess = np.clip(guess, np.array(lo[:4]) + 1e-9, np.array(hi[:4]) - 1e-9)
                starts.append(np.concatenate([guess, [d0]]) if fit_delay else guess)
    # Most promising start first; the others only run if it does not explain the FRF to within a few
    # times its random error (each residual evaluation builds a ShakerModel, so this saves time).
    start_cost = [float(np.sum(residuals(x0) ** 2)) for x0 in starts]
    starts = [starts[i] for i in np.argsort(start_cost)]
    best = None
    nfev = len(starts)
    for x0 in starts:
        try:
            res = optimize.least_squares(residuals, x0, bounds=(lo, hi), method="trf", x_scale="jac")
        except ValueError:
            continue
        nfev += res.nfev
        if np.all(np.isfinite(res.x)) and (best is None or res.cost < best[0].cost):
            best = (res, x0)
        if best is not None and 2.0 * best[0].cost / max(best[0].fun.size - best[0].x.size, 1) < GOOD_CHI2:
            break
    if best is None:
        raise IdentificationError("the FRF fit did not converge from any start: check the test data")
    res, x0 = best
    params, delay = unpack(res.x)
    initial, _ = unpack(x0)
    n_res, n_par = res.fun.size, res.x.size
    dof = max(n_res - n_par, 1)
    chi2 = 2.0 * res.cost / dof
    jac = res.jac
    try:
        bread = np.linalg.inv(jac.T @ jac)
        cov = bread * chi2 * frf.bin_correlation
        # widened (never narrowed) to the residual's own correlation across bins: see _hac_covariance
        hac = _hac_covariance(jac, res.fun, bread, n_bins=f.size)
        scale = np.sqrt(np.maximum(1.0, np.diag(hac) / np.where(np.diag(cov) > 0, np.diag(cov), np.inf)))
        cov = cov * np.outer(scale, scale)
    except np.linalg.LinAlgError:
        cov = np.full((n_par, n_par), np.nan)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    names = PARAM_NAMES + (("delay_samples",) if fit_delay else ())
    # Parameters are logarithms: d(p) = p d(log p).
    std_errors = {k: float(getattr(params, k) * sd[i]) for i, k in enumerate(PARAM_NAMES)}
    std_errors["delay_samples"] = float(sd[4]) if fit_delay else 0.0
    err = np.log(model_frf(params, f, fs, delay) / h)
    residual = float(np.sqrt(np.sum(wts**2 * np.abs(err) ** 2) / np.sum(wts**2)))
    return FitResult(params=params, std_errors=std_errors, correlation=corr, fitted_names=names,
                     delay_samples=delay, delay_fitted=fit_delay, residual=residual,
                     reduced_chi2=float(chi2), n_bins=int(f.size), nfev=nfev, success=bool(res.success),
                     message=str(res.message), initial=initial)


def hac_lag_bins(n_bins: int) -> int:
    """Bins over which :func:`_hac_covariance` sums the residual's correlation: the Blackman window's own
    (about 3 bins either side) and, on a long FRF, ``n_bins ** (1/3)`` (the usual rate for a kernel estimate)."""
    return max(8, math.ceil(n_bins ** (1.0 / 3.0)))


def _hac_covariance(jac: np.ndarray, residual: np.ndarray, bread: np.ndarray, n_bins: int) -> np.ndarray:
    """The fit's covariance allowing for correlated residuals (Newey-West, Bartlett kernel, over frequency).

    The textbook covariance ``(J^T J)^-1 chi2`` assumes independent residuals; the window's leakage makes
    neighbouring bins correlated (the fixed factor ``N sum(w^4) / (sum(w^2))^2`` accounts for that alone),
    and a misfit Eq. (1) cannot remove (a flexible base, a distorting amplifier, a drifting sensor) leaves a
    smooth residual correlated over many bins: then the parameters vary from test to test far more than
    that formula says. The sandwich ``B M B`` with ``B = (J^T J)^-1`` and ``M = sum_k w_k sum_i g_i g_{i+k}^T``
    (``g_i = J_i r_i``, the magnitude and the phase rows each a series over frequency, ``w_k = 1 - k / (L + 1)``
    up to ``L = hac_lag_bins(n)``) estimates the variance from the residual's own correlation, so it is
    about the textbook one where the residual is the H1 estimate's random error, and wider where it is not.
    """
    half = residual.size // 2  # the magnitude rows, then the phase rows (fit_params' residuals)
    lag = min(hac_lag_bins(n_bins), max(half - 1, 0))
    meat = np.zeros((jac.shape[1], jac.shape[1]))
    for part in (slice(0, half), slice(half, residual.size)):
        g = jac[part] * residual[part][:, None]
        meat += g.T @ g
        for k in range(1, lag + 1):
            c = g[k:].T @ g[:-k]
            meat += (1.0 - k / (lag + 1.0)) * (c + c.T)
    return bread @ meat @ bread


@dataclass
class TimeFit:
    """Result of :func:`fit_time_domain`.

    Attributes:
        params: the fitted parameters (the start's limits, mass and fields not fitted kept).
        start_nrmse: RMS of (start's simulated - measured force) over RMS of the measured force.
        nrmse: the same for the fitted parameters.
        nfev: residual evaluations.
    """

    params: ShakerParams
    start_nrmse: float
    nrmse: float
    nfev: int
    #: 1-sigma relative uncertainty of K_A, omega_A, xi_A, eps from the fit's Jacobian (white-residual
    #: least-squares theory: a lower bound where the residual is correlated)
    sigma_rel: dict[str, float] = dataclasses.field(default_factory=dict)

    def changes_pct(self, start: ShakerParams) -> dict[str, float]:
        """Relative change of each fitted parameter from ``start``, % (latency: change in ms)."""
        out = {k: 100.0 * (getattr(self.params, k) / getattr(start, k) - 1.0) for k in PARAM_NAMES}
        out["latency_ms"] = 1e3 * (self.params.latency_s - start.latency_s)
        return out


def fit_time_domain(drives_v: Sequence[np.ndarray], forces_n: Sequence[np.ndarray], fs_hz: float,
                    start: ShakerParams, *, fit_latency: bool = True,
                    max_latency_s: float = MAX_FIT_LATENCY_S,
                    region: tuple[ShakerParams, float, float] | None = None) -> TimeFit:
    """Fit K_A, omega_A, xi_A, eps (and the latency) to measured (drive, force) pairs in the time domain.

    Where :func:`fit_params` needs a broadband test, this uses whatever was played (e.g. the lab
    loop's plays, each simulated from rest): least squares of the simulated minus the measured force
    on the model's own discretisation, parameters as logarithms, the latency (samples) from a grid of
    whole samples first (its cost has a local minimum per period of the dominant frequency).

    Args:
        drives_v: the drives as played (each followed by the 0 V the DAQ held while it still recorded).
        forces_n: the measured force for each drive (same lengths).
        fs_hz: sampling rate, Hz.
        start: the parameters to start from (and to copy the rest from).
        fit_latency: also fit ``latency_s`` (within 0 .. ``max_latency_s``).
        max_latency_s: the latency's upper bound, s.
        region: ``(center, rel, latency_s)``: keep each of K_A, omega_A, xi_A, eps within ``1 +- rel`` of
            ``center``'s and the latency within ``+- latency_s`` of its (default: within 3 x of ``start``).
    """
    pairs = [(np.asarray(v, dtype=float), np.asarray(f, dtype=float)) for v, f in zip(drives_v, forces_n)]
    if not pairs or any(v.shape != f.shape or v.ndim != 1 or v.size < 16 for v, f in pairs):
        raise IdentificationError("fit_time_domain: expected pairs of equally long 1-D drive and force signals")
    scale = float(np.sqrt(np.mean(np.concatenate([f for _, f in pairs]) ** 2))) or 1.0
    max_lat = max_latency_s * fs_hz

    def params_of(theta: np.ndarray) -> ShakerParams:
        k, w, xi, eps = np.exp(theta[:4])
        lat = float(np.clip(theta[4], 0.0, max_lat)) / fs_hz if fit_latency else start.latency_s
        return dataclasses.replace(start, k_a_n_per_v=k, omega_a_rad_s=w, xi_a=xi, epsilon_rad_s=eps, latency_s=lat)

    def residuals(theta: np.ndarray) -> np.ndarray:
        model = ShakerModel(params_of(theta), fs_hz=fs_hz, stroke_mode="ignore")
        b, a = model.transfer_function("force")
        return np.concatenate([signal.lfilter(b, a, v) - f for v, f in pairs]) / scale

    theta0 = np.log([start.k_a_n_per_v, start.omega_a_rad_s, start.xi_a, start.epsilon_rad_s])
    theta0 = np.append(theta0, start.latency_s * fs_hz)
    start_cost = float(np.sqrt(np.mean(residuals(theta0) ** 2)))
    nfev = 1
    if fit_latency:
        grid = np.arange(0.0, np.floor(max_lat) + 1.0)
        costs = []
        for lat in grid:
            costs.append(float(np.sum(residuals(np.append(theta0[:4], lat)) ** 2)))
        nfev += grid.size
        theta0[4] = grid[int(np.argmin(costs))]
    lo = np.append(theta0[:4] - math.log(3.0), 0.0)
    hi = np.append(theta0[:4] + math.log(3.0), max(max_lat, 1e-9))
    if region is not None:
        center, rel, lat_window = region
        c = np.log([center.k_a_n_per_v, center.omega_a_rad_s, center.xi_a, center.epsilon_rad_s])
        lo[:4], hi[:4] = c + math.log(1.0 - rel), c + math.log(1.0 + rel)
        lo[4] = max(0.0, (center.latency_s - lat_window) * fs_hz)
        hi[4] = max(min(max_lat, (center.latency_s + lat_window) * fs_hz), lo[4] + 1e-9)
    x0 = np.clip(theta0, lo + 1e-12, hi - 1e-12)
    free = slice(None) if fit_latency else slice(0, 4)

    def fun(th: np.ndarray) -> np.ndarray:
        full = x0.copy()
        full[free] = th
        return residuals(full)

    res = optimize.least_squares(fun, x0[free], bounds=(lo[free], hi[free]), method="trf", x_scale="jac",
                                 diff_step=1e-4, max_nfev=100)
    theta = x0.copy()
    theta[free] = res.x
    params = params_of(theta)
    cost = float(np.sqrt(np.mean(residuals(theta) ** 2)))
    if cost > start_cost:  # the descent never ends worse than where it started
        params, cost = start, start_cost
    sigma: dict[str, float] = {}
    jac = np.asarray(res.jac)[:, :4]  # the log-parameters: their sigma is the relative one
    dof = max(jac.shape[0] - res.x.size, 1)
    try:
        cov = np.linalg.inv(jac.T @ jac) * float(res.fun @ res.fun) / dof
        sigma = {name: float(np.sqrt(max(cov[i, i], 0.0))) for i, name in enumerate(PARAM_NAMES)}
    except np.linalg.LinAlgError:
        pass
    return TimeFit(params=params, start_nrmse=start_cost, nrmse=cost, nfev=nfev + int(res.nfev), sigma_rel=sigma)


# -- synthetic tests -----------------------------------------------------------------------------
def simulate_test(
    params: ShakerParams | None = None,
    duration_s: float = 600.0,
    noise: float = 0.02,
    seed: int = 0,
    fs_hz: float = 1000.0,
    stroke_mode: str = "ignore",
    amplitude_v: float | None = None,
    bandwidth_hz: float | None = None,
) -> dict[str, np.ndarray]:
    """A synthetic white-noise test of a shaker, as a DAQ would record it.

    The drive is i.i.d. uniform white noise within +-``amplitude_v`` (default ``v_limit_v``, the
    paper's +-5 V) at ``fs_hz``; with ``bandwidth_hz`` it is instead Gaussian noise low-passed
    (4th-order Butterworth, zero phase) to that bandwidth, scaled to an RMS of ``amplitude_v / 3``
    and clipped at +-``amplitude_v``. The response is ``ShakerModel.simulate`` (the project's one
    discretisation). Rows hold simultaneous samples: the acceleration in row ``k`` is the model's
    response to ``V[..k-1]`` (the model reads it one sample after ``V[k-1]`` is written), so
    :func:`fit_params` finds a delay of 1 sample.

    Args:
        params: the shaker (default: the paper's APS 400).
        duration_s: test length, s.
        noise: sensor noise: white Gaussian noise added to the acceleration with an RMS of
            ``noise`` times the RMS of the true acceleration (0.02 = 2 %).
        seed: seed of the drive and the noise.
        fs_hz: sampling rate, Hz.
        stroke_mode: ``"ignore"`` (linear), ``"endstop"`` (end-stop impacts beyond +-stroke) or
            ``"terminate"`` (linear, like ``"ignore"``); a linear run beyond the stroke warns.
        amplitude_v: drive peak, V (default ``params.v_limit_v``).
        bandwidth_hz: band-limit the drive (``None``: white up to the Nyquist frequency).

    Returns:
        ``{"t_s", "voltage_v", "acceleration_m_s2"}`` arrays (the columns of a test file).
    """
    p = params if params is not None else ShakerParams()
    n = round(duration_s * fs_hz)
    if not (math.isfinite(duration_s) and n >= 2):
        raise IdentificationError(f"duration_s: expected a positive duration of at least 2 samples, got {duration_s!r}")
    if not (math.isfinite(noise) and noise >= 0):
        raise IdentificationError(f"noise: expected a relative RMS noise >= 0 (e.g. 0.02), got {noise!r}")
    amp = p.v_limit_v if amplitude_v is None else float(amplitude_v)
    if not (math.isfinite(amp) and amp > 0):
        raise IdentificationError(f"amplitude_v: expected a positive drive amplitude, got {amplitude_v!r}")
    model = ShakerModel(p, fs_hz=fs_hz, stroke_mode=stroke_mode)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    if bandwidth_hz is None:
        volts = rng.uniform(-amp, amp, n)
    else:
        if not (0 < bandwidth_hz < fs_hz / 2):
            raise IdentificationError(f"bandwidth_hz: expected 0 < bandwidth < fs/2 = {fs_hz / 2:g}, got {bandwidth_hz!r}")
        sos = signal.butter(4, bandwidth_hz, fs=fs_hz, output="sos")
        g = signal.sosfiltfilt(sos, rng.standard_normal(n))
        volts = np.clip(g * (amp / 3.0) / g.std(), -amp, amp)
    if stroke_mode == "endstop" and n > 60_000:
        print(f"simulating {n / fs_hz:.0f} s with end stops (sample by sample) ...", file=sys.stderr, flush=True)
    res = model.simulate(volts)
    # Row k is read when V[k] is written: it holds the response to V[..k-1] (the mass starts at rest).
    accel = np.concatenate([[0.0], res.force_n[:-1]]) / p.moving_mass_kg
    if noise > 0:
        accel = accel + noise * np.sqrt(np.mean(accel**2)) * rng.standard_normal(n)
    if res.stroke_violated and stroke_mode != "endstop":
        peak_mm = 1e3 * float(np.max(np.abs(res.displacement_m)))
        warnings.warn(
            f"simulated test: the linear model moves the mass to {peak_mm:.1f} mm, beyond the "
            f"+-{1e3 * p.stroke_m:g} mm stroke (first at {res.first_violation / fs_hz:.2f} s); a real shaker would "
            "hit its end stops: lower amplitude_v or simulate with stroke_mode='endstop'",
            DistortionWarning, stacklevel=2)
    return {"t_s": np.arange(n) / fs_hz, "voltage_v": res.voltage_v, "acceleration_m_s2": accel}


def write_test(path: str | Path, test: dict[str, np.ndarray]) -> None:
    """Write a test (the columns of :func:`simulate_test`) as CSV, atomically."""
    atomic_write_csv(path, test, fmt="%.9g")


# -- the whole identification --------------------------------------------------------------------
@dataclass
class IdentificationResult:
    """Everything :func:`identify` found.

    Attributes:
        params: the identified shaker (what ``--out`` holds).
        fit: the fit with uncertainties and residuals.
        frf: the experimental FRF.
        record: the test data used.
        diagnostics: time-domain and coherence checks (see :func:`check_distortion`).
        warnings: the distortion warnings issued (also emitted as :class:`DistortionWarning`).
        wall_s: time taken, s.
    """

    params: ShakerParams
    fit: FitResult
    frf: FRFEstimate
    record: ShakerTestRecord
    diagnostics: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    def uncertainty(self) -> dict[str, float]:
        """1-sigma uncertainties of the identified parameters (``shaker.yaml``'s ``uncertainty:`` block)."""
        out = {k: float(v) for k, v in self.fit.std_errors.items() if k in PARAM_NAMES and math.isfinite(v)}
        if self.fit.delay_fitted and math.isfinite(self.fit.std_errors.get("delay_samples", math.nan)):
            out["latency_s"] = float(self.fit.std_errors["delay_samples"]) / self.record.fs_hz
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain data for the JSON report."""
        return {
            "source": self.record.source,
            "fs_hz": self.record.fs_hz,
            "duration_s": self.record.duration_s,
            "response_column": self.record.response_column,
            "moving_mass_kg": self.record.moving_mass_kg,
            "reading": self.record.reading,
            "frf": {"segment_samples": self.frf.segment_samples, "n_averages": self.frf.n_averages,
                    "window": self.frf.window, "overlap": 0.5, "f_min_hz": self.frf.f_min_hz,
                    "f_max_hz": self.frf.f_max_hz, "n_bins": int(self.frf.freqs_hz.size),
                    "resolution_hz": self.frf.fs_hz / self.frf.segment_samples},
            "fit": self.fit.to_dict(),
            "diagnostics": self.diagnostics,
            "frf_data": {"freqs_hz": self.frf.freqs_hz,
                         "magnitude_db_re_1_n_per_v": 20 * np.log10(np.abs(self.frf.h_n_per_v)),
                         "phase_deg": np.degrees(np.angle(self.frf.h_n_per_v)),
                         "coherence": self.frf.coherence},
            "warnings": list(self.warnings),
            "wall_s": self.wall_s,
        }


def _delayed(x: np.ndarray, delay_samples: float) -> np.ndarray:
    """``x`` delayed by a (fractional) number of samples, zero before the start (FFT, zero-padded)."""
    pad = math.ceil(abs(delay_samples)) + 16
    n = x.size
    spec = np.fft.rfft(x, n + pad)
    k = np.arange(spec.size)
    shifted = np.fft.irfft(spec * np.exp(-2j * np.pi * k * delay_samples / (n + pad)), n + pad)
    return shifted[:n]


def check_distortion(record: ShakerTestRecord, fit: FitResult, frf: FRFEstimate) -> tuple[dict[str, Any], list[str]]:
    """Compare the test with the fitted linear model; return diagnostics and warning messages.

    Checks: (1) the displacement the fitted linear model predicts for the recorded drive against the
    stroke; (2) impacts: samples where the measured force departs from the linear prediction by
    more than ``IMPACT_SIGMA`` robust standard deviations (band above ``f_min_hz``); (3) the median
    coherence where the shaker is effective (within 20 dB of its peak); (4) a delay that is
    neither of the two sampling conventions (0 or 1 sample).
    """
    p = fit.params
    fs = record.fs_hz
    v_max = float(np.max(np.abs(record.voltage_v)))
    # The check must see the recorded drive, not the product's v_limit saturation.
    unsaturated = max(p.v_limit_v, 1.001 * v_max)
    lin = ShakerModel(ShakerParams(**{**p.to_dict(), "v_limit_v": unsaturated,
                                      "amplifier_max_v": max(p.amplifier_max_v, unsaturated)}),
                      fs_hz=fs, stroke_mode="ignore")
    sim = lin.simulate(record.voltage_v)
    predicted = _delayed(sim.force_n, fit.delay_samples)
    resid = record.force_n - predicted
    measured = record.force_n - np.mean(record.force_n)
    if frf.f_min_hz > 0:
        sos = signal.butter(2, frf.f_min_hz, btype="highpass", fs=fs, output="sos")
        resid = signal.sosfiltfilt(sos, resid)
        measured = signal.sosfiltfilt(sos, measured)
    edge = min(int(fs), resid.size // 10)  # edge effects of the filters and of the delay
    core = resid[edge: resid.size - edge] if edge else resid
    robust_sd = 1.4826 * float(np.median(np.abs(core - np.median(core))))
    outliers = np.abs(core - np.median(core)) > IMPACT_SIGMA * robust_sd if robust_sd > 0 else np.zeros(core.size, bool)
    events = int(np.count_nonzero(np.diff(outliers.astype(np.int8)) == 1) + (1 if outliers.size and outliers[0] else 0))
    nrmse = float(np.sqrt(np.mean(core**2)) / max(np.sqrt(np.mean(measured[edge: measured.size - edge] ** 2)), 1e-300))
    mag = np.abs(model_frf(p, frf.freqs_hz, fs))
    effective = mag >= mag.max() / 10.0
    coh_eff = float(np.median(frf.coherence[effective]))
    max_disp = float(np.max(np.abs(sim.displacement_m)))
    diag = {
        "predicted_max_displacement_m": max_disp,
        "stroke_m": p.stroke_m,
        "impact_events": events,
        "impact_samples": int(outliers.sum()),
        "residual_robust_sd_n": robust_sd,
        "time_domain_nrmse": nrmse,
        "median_coherence": float(np.median(frf.coherence)),
        "median_coherence_effective_band": coh_eff,
        "effective_band_hz": [float(frf.freqs_hz[effective].min()), float(frf.freqs_hz[effective].max())],
        "reduced_chi2": fit.reduced_chi2,
        "delay_samples": fit.delay_samples,
    }
    msgs: list[str] = []
    src = record.source
    if max_disp > p.stroke_m:
        first = int(np.argmax(np.abs(sim.displacement_m) > p.stroke_m))
        msgs.append(
            f"{src}: the fitted linear model moves the mass up to {1e3 * max_disp:.1f} mm for this drive, beyond the "
            f"+-{1e3 * p.stroke_m:g} mm stroke (first at {first / fs:.2f} s): the test probably hit the end stops, "
            "so the FRF mixes in impact distortion; repeat at a lower amplifier gain or drive level")
    if events >= 3:
        msgs.append(
            f"{src}: {events} impact-like events ({int(outliers.sum())} samples where the measured force departs from "
            f"the fitted linear model by more than {IMPACT_SIGMA:g} x {robust_sd:.3g} N): end-stop impacts or another "
            "nonlinearity distort the test; the fitted parameters describe only its best linear approximation")
    if coh_eff < MIN_COHERENCE:
        lo_hz, hi_hz = diag["effective_band_hz"]
        msgs.append(
            f"{src}: low coherence: median {coh_eff:.2f} between {lo_hz:.2f} and {hi_hz:.2f} Hz (below "
            f"{MIN_COHERENCE:g}): noise or nonlinear distortion (e.g. end-stop impacts) dominates the response")
    if frf.n_unexcited_bins > 0.05 * (frf.n_unexcited_bins + frf.freqs_hz.size):
        msgs.append(
            f"{src}: the drive excites only {frf.freqs_hz.min():.2f}-{frf.freqs_hz.max():.2f} Hz of the requested "
            f"{frf.f_min_hz:g}-{frf.f_max_hz:g} Hz ({frf.n_unexcited_bins} bins where its PSD is far below its peak were "
            "not fitted): parameters acting outside that band (e.g. epsilon) are poorly determined, see their "
            "standard errors; a white-noise drive over the whole band identifies them")
    msgs += class_warnings(p, src)
    d = fit.delay_samples
    if fit.delay_fitted and min(abs(d - b) for b in delay_bounds_samples(fs)) < 1e-3:
        msgs.append(
            f"{src}: the force lags the drive by {d:.2f} samples ({1e3 * d / fs:.2f} ms) relative to the model's sample "
            "convention, at the bound of the fitted range: the true delay may lie beyond it; check the DAQ timing "
            "or column alignment, or give the delay explicitly (--delay-samples)")
    return diag, msgs


#: a fitted parameter this far from the model it is compared with (the APS 400's class by default) is named, relative
CLASS_WARN_REL = 0.30

def class_warnings(params: ShakerParams, source: str, expected: ShakerParams | None = None) -> list[str]:
    """Warnings for fitted parameters far (> :data:`CLASS_WARN_REL`) from ``expected`` (default: the APS 400's class),
    naming the likely unit error where K_A is off by a units factor."""
    ref = expected or ShakerParams()
    what = "the model given" if expected is not None else "the APS 400's class"
    far = []
    for name in ("k_a_n_per_v", "omega_a_rad_s", "xi_a", "epsilon_rad_s"):
        ratio = getattr(params, name) / getattr(ref, name)
        if abs(ratio - 1.0) > CLASS_WARN_REL:
            far.append(f"{name} {getattr(params, name):.4g} ({100 * (ratio - 1):+.0f} %)")
    if not far:
        return []
    k_ratio = params.k_a_n_per_v / ref.k_a_n_per_v
    hint = unit_hint(k_ratio, "force", f"the K_A of {what}")
    return [f"{source}: fitted {', '.join(far)} far from {what}" + (f": {hint[0]}; {hint[1]}" if hint else
            ": check the units and sensitivities of the test's columns (force in N or acceleration in m/s^2, "
            "drive in V)")]


def identify(
    source: str | Path | ShakerTestRecord,
    segment_samples: int | None = None,
    f_min_hz: float = DEFAULT_F_MIN_HZ,
    f_max_hz: float = DEFAULT_F_MAX_HZ,
    moving_mass_kg: float = ShakerParams.moving_mass_kg,
    stroke_m: float = ShakerParams.stroke_m,
    v_limit_v: float = ShakerParams.v_limit_v,
    delay_samples: float | None = None,
) -> IdentificationResult:
    """Identify Eq. (1) from a test file (or record): H1 FRF, fit, distortion checks.

    Distortion findings are emitted as :class:`DistortionWarning` and listed in the result.
    See :func:`estimate_frf` and :func:`fit_params` for the arguments. ``moving_mass_kg`` converts a
    file's acceleration to force and goes into the result's params; a ``ShakerTestRecord`` already
    holds force, so there it only goes into the params.
    """
    t0 = time.perf_counter()
    record = source if isinstance(source, ShakerTestRecord) else read_test(source, moving_mass_kg=moving_mass_kg)
    frf = estimate_frf(record.voltage_v, record.force_n, record.fs_hz, segment_samples=segment_samples,
                       f_min_hz=f_min_hz, f_max_hz=f_max_hz, source=record.source)
    fit = fit_params(frf, moving_mass_kg=moving_mass_kg, stroke_m=stroke_m, v_limit_v=v_limit_v,
                     delay_samples=delay_samples)
    diag, msgs = check_distortion(record, fit, frf)
    for msg in msgs:
        warnings.warn(msg, DistortionWarning, stacklevel=2)
    # The delay beyond simultaneous sampling is the DAQ's latency: part of the shaker from here on.
    params = dataclasses.replace(fit.params, latency_s=latency_from_delay(fit.delay_samples, record.fs_hz))
    return IdentificationResult(params=params, fit=fit, frf=frf, record=record, diagnostics=diag,
                                warnings=msgs, wall_s=time.perf_counter() - t0)


# -- figure --------------------------------------------------------------------------------------
def plot_frf(frf: FRFEstimate, fit: FitResult, path: str | Path, title: str | None = None) -> Path:
    """A PNG like the paper's Fig. 4: experimental and fitted FRF (dB re 1 N/V, phase) and coherence."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    f = frf.freqs_hz
    h_fit = model_frf(fit.params, f, frf.fs_hz, fit.delay_samples)
    fit_phase = np.unwrap(np.angle(h_fit))
    # Experimental phase on the fitted curve's branch, so noise near +-180 degrees does not jump.
    exp_phase = fit_phase + np.angle(frf.h_n_per_v / h_fit)
    p = fit.params
    label = (f"fit: K_A={p.k_a_n_per_v:.0f} N/V, omega_A={p.omega_a_rad_s:.2f} rad/s, xi_A={p.xi_a:.3f}, "
             f"eps={p.epsilon_rad_s:.2f} rad/s")
    fig = Figure(figsize=(8.0, 7.5), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax_m, ax_p, ax_c = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2, 1.3]})
    ax_m.semilogx(f, 20 * np.log10(np.abs(frf.h_n_per_v)), color="tab:blue", lw=0.7, label="experimental (H1)")
    ax_m.semilogx(f, 20 * np.log10(np.abs(h_fit)), color="tab:red", lw=1.4, ls="--", label=label)
    ax_m.set(ylabel="|G_A| (dB re 1 N/V)", title=title or "Actuator FRF G_A (Eq. 1)")
    ax_m.legend(loc="lower center", fontsize=8)
    ax_p.semilogx(f, np.degrees(exp_phase), color="tab:blue", lw=0.7)
    ax_p.semilogx(f, np.degrees(fit_phase), color="tab:red", lw=1.4, ls="--",
                  label=f"fit (delay {fit.delay_samples:.2f} samples)")
    ax_p.set(ylabel="phase (deg)")
    ax_p.legend(loc="lower left", fontsize=8)
    ax_c.semilogx(f, frf.coherence, color="tab:green", lw=0.7)
    ax_c.set(ylabel="coherence", xlabel="frequency (Hz)", ylim=(0, 1.05))
    # the band the fit used: its first bin is the first one at or above f_min_hz (fs / segment apart), and the
    # bins the drive hardly excites are dropped, so it can be much narrower than the one asked for
    asked = ("" if (f.min() <= 1.001 * frf.f_min_hz and f.max() >= 0.999 * frf.f_max_hz)
             else f" (asked {frf.f_min_hz:g}–{frf.f_max_hz:g} Hz)")
    ax_c.set_title(f"Welch/Blackman {frf.segment_samples} samples, {frf.n_averages} averages, "
                   f"fitted {f.min():.3g}–{f.max():.3g} Hz{asked}; fit residual {fit.residual:.3g}",
                   fontsize=8, color="0.3")
    for ax in (ax_m, ax_p, ax_c):
        ax.grid(True, which="both", alpha=0.3)
    ax_c.set_xlim(f.min(), f.max())
    return atomic_write_png(path, fig)


# -- command line --------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    defaults = ShakerParams()
    ap = argparse.ArgumentParser(
        prog="python -m shaker_env.identify",
        description="Identify Eq. (1) (K_A, omega_A, xi_A, epsilon) from a white-noise shaker test, "
                    "or write a synthetic test (--simulate).",
        epilog="examples:\n"
               "  python -m shaker_env.identify --simulate --duration 600 --noise 0.02 --out test.csv\n"
               "  python -m shaker_env.identify --input test.csv --out shaker.yaml --plot frf.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--input", type=Path, help="test file: t_s,voltage_v,acceleration_m_s2 (or force_n); CSV/TSV in "
                    "any dialect, units in the header (e.g. 'Acc [g]'), .tdms or .mat (shaker_env.daq)")
    ap.add_argument("--daq", type=Path, default=None, metavar="YAML",
                    help="the DAQ's column names, units and sensitivities: a YAML file with a daq: block (a config) "
                         "or the block itself (columns:, units:, sensitivity:)")
    ap.add_argument("--out", type=Path, required=True,
                    help="identified ShakerParams YAML (or, with --simulate, the test CSV to write)")
    ap.add_argument("--plot", type=Path, default=None, help="write the FRF figure (PNG, like Fig. 4)")
    ap.add_argument("--report", type=Path, default=None, help="write the fit, uncertainties and checks as JSON")
    g = ap.add_argument_group("FRF and fit")
    g.add_argument("--segment", type=int, default=None, metavar="SAMPLES",
                   help=f"Welch segment (Blackman window) length; default {DEFAULT_SEGMENT_S:g} s "
                        "(the paper's 60000 points at 1 kHz)")
    g.add_argument("--f-min", type=float, default=DEFAULT_F_MIN_HZ, metavar="HZ",
                   help=f"ignore bins below this (accelerometer's lower limit; default {DEFAULT_F_MIN_HZ:g})")
    g.add_argument("--f-max", type=float, default=DEFAULT_F_MAX_HZ, metavar="HZ",
                   help=f"ignore bins above this (default {DEFAULT_F_MAX_HZ:g})")
    g.add_argument("--delay-samples", type=float, default=None,
                   help="hold the response delay fixed (samples; 1 = simultaneous sampling); default: fitted")
    g.add_argument("--mass", type=float, default=defaults.moving_mass_kg, metavar="KG",
                   help=f"moving mass: force = mass x acceleration, and written to the YAML (default {defaults.moving_mass_kg:g})")
    g.add_argument("--stroke", type=float, default=defaults.stroke_m, metavar="M",
                   help=f"half stroke written to the YAML and used by the checks (default {defaults.stroke_m:g})")
    g.add_argument("--v-limit", type=float, default=defaults.v_limit_v, metavar="V",
                   help=f"amplifier input limit written to the YAML (default {defaults.v_limit_v:g})")
    s = ap.add_argument_group("--simulate: write a synthetic test instead of identifying")
    s.add_argument("--simulate", action="store_true", help="simulate a white-noise test and write it to --out")
    s.add_argument("--shaker", type=Path, default=None, help="ShakerParams YAML to simulate (default: the paper's); "
                   "with --input: the model the fit is compared with (a parameter > 30 %% off is warned about)")
    s.add_argument("--duration", type=float, default=600.0, metavar="S", help="test length (default 600)")
    s.add_argument("--noise", type=float, default=0.02,
                   help="sensor noise: RMS of white noise on the acceleration relative to its RMS (default 0.02 = 2 %%)")
    s.add_argument("--seed", type=int, default=0, help="seed of the drive and the noise (default 0)")
    s.add_argument("--fs", type=float, default=1000.0, metavar="HZ", help="sampling rate (default 1000)")
    s.add_argument("--stroke-mode", choices=["ignore", "endstop"], default="ignore",
                   help="linear suspension (default) or end-stop impacts beyond the stroke")
    s.add_argument("--amplitude", type=float, default=None, metavar="V",
                   help="drive peak (default: v_limit, +-5 V): uniform white noise within +-amplitude")
    s.add_argument("--bandwidth", type=float, default=None, metavar="HZ",
                   help="band-limit the drive: Gaussian, low-passed, RMS amplitude/3, clipped at +-amplitude")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace --out, --plot and --report where they exist (never an input file)")
    return ap


#: the longest test --simulate writes, in samples (about 1.6 GB of columns)
MAX_SIMULATED_SAMPLES = 50_000_000


def _check_options(args: argparse.Namespace) -> None:
    """Refuse options no test has, before any work (each one line naming the option)."""
    def finite(name: str, value: float | None, low: float, strict: bool = True, unit: str = "") -> None:
        if value is None:
            return
        ok = math.isfinite(value) and (value > low if strict else value >= low)
        if not ok:
            raise IdentificationError(f"--{name} {value:g}: expected a finite number {'>' if strict else '>='} "
                                      f"{low:g}{unit}")

    finite("delay-samples", args.delay_samples, 1.0, strict=False,
           unit=" (1: the DAQ's one-sample convention; each sample more is 1/fs of latency)")
    for name in ("f-min", "mass", "stroke", "v-limit"):
        finite(name, getattr(args, name.replace("-", "_")), 0.0)
    finite("f-max", args.f_max, args.f_min if math.isfinite(args.f_min) else 0.0)
    if args.simulate:
        finite("fs", args.fs, 0.0, unit=" Hz")
        finite("duration", args.duration, 0.0, unit=" s")
        finite("noise", args.noise, 0.0, strict=False)
        finite("bandwidth", args.bandwidth, 0.0, unit=" Hz")
        if args.duration * args.fs > MAX_SIMULATED_SAMPLES:
            raise IdentificationError(f"--duration {args.duration:g} s at --fs {args.fs:g} Hz: "
                                      f"{args.duration * args.fs:.3g} samples, more than the "
                                      f"{MAX_SIMULATED_SAMPLES:.0e} a test file holds here")
        finite("amplitude", args.amplitude, 0.0, unit=" V")


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse an output that is an input, twice named, a folder, or (without ``--overwrite``) an existing file.

    identify writes whatever it is told to: a recording given as ``--out`` would be replaced by the YAML.
    """
    inputs = {name: path for name, path in (("--input", args.input), ("--shaker", args.shaker),
                                            ("--daq", args.daq)) if path is not None}
    outputs = [(name, path) for name, path in (("--out", args.out), ("--plot", args.plot),
                                               ("--report", args.report)) if path is not None]
    seen: dict[Path, str] = {}
    for name, path in outputs:
        where = Path(path).resolve()
        for in_name, in_path in inputs.items():
            if Path(in_path).resolve() == where:
                raise IdentificationError(f"{name} {path} is also {in_name}: it would be replaced; nothing written")
        if where in seen:
            raise IdentificationError(f"{name} {path} is also {seen[where]}: one would replace the other")
        seen[where] = name
        if Path(path).is_dir():
            raise IdentificationError(f"{name} {path}: a folder; expected a file path")
        if Path(path).exists() and not args.overwrite:
            raise IdentificationError(f"{name} {path}: exists; identify replaces no file unasked: pass --overwrite, "
                                      "or choose another path")


def _daq_block(path: Path) -> dict[str, Any]:
    """The ``daq:`` block of a YAML file (a config's, or the file itself)."""
    from shaker_env.io import load_yaml

    try:
        data = load_yaml(path.read_text(encoding="utf-8"), str(path))
    except OSError as exc:
        raise IdentificationError(f"--daq {path}: cannot be read ({exc.strerror or exc})") from None
    if isinstance(data, dict) and "daq" in data:
        data = data["daq"]
    if not isinstance(data, dict) or set(data) - {"columns", "units", "sensitivity", "delimiter", "decimal"}:
        raise IdentificationError(f"--daq {path}: expected a mapping with columns:, units:, sensitivity: "
                                  "(optionally delimiter:, decimal:), or a config with a daq: block")
    return data


def _print_summary(res: IdentificationResult) -> None:
    rec, frf, fit, dg = res.record, res.frf, res.fit, res.diagnostics
    if rec.reading:
        from shaker_env.daq import DaqRecording

        print("read " + DaqRecording({"t_s": rec.t_s}, rec.fs_hz, rec.reading).summary())
    resp = (f"force = {rec.moving_mass_kg:g} kg x {rec.response_column}" if rec.response_column == "acceleration_m_s2"
            else "force from force_n")
    print(f"test {rec.source}: {rec.duration_s:.1f} s at {rec.fs_hz:g} Hz, {resp}")
    print(f"H1 FRF: Blackman window of {frf.segment_samples} samples ({frf.fs_hz / frf.segment_samples:.4g} Hz "
          f"resolution), {frf.n_averages} averages (50 % overlap), {frf.freqs_hz.min():.3g}-{frf.freqs_hz.max():.3g} Hz, "
          f"{frf.freqs_hz.size} bins, median coherence {dg['median_coherence']:.3f}")
    p, sd = fit.params, fit.std_errors
    rel = fit.relative_errors()
    extra = {"omega_a_rad_s": f"  ({p.omega_a_rad_s / (2 * math.pi):.3f} Hz)",
             "epsilon_rad_s": f"  ({p.epsilon_rad_s / (2 * math.pi):.3f} Hz)"}
    for k in PARAM_NAMES:
        print(f"  {k:<14} = {getattr(p, k):12.5g} +- {sd[k]:.2g}  ({100 * rel[k]:.2g} %){extra.get(k, '')}")
    how = f"+- {sd['delay_samples']:.2g}" if fit.delay_fitted else "(fixed)"
    print(f"  {'delay':<14} = {fit.delay_samples:12.4g} {how} samples ({1e3 * fit.delay_samples / frf.fs_hz:.3g} ms)")
    print(f"fit residual {fit.residual:.3g} (weighted RMS |log H_fit/H|), reduced chi2 {fit.reduced_chi2:.3g}, "
          f"time-domain NRMSE {100 * dg['time_domain_nrmse']:.3g} %, predicted max displacement "
          f"{1e3 * dg['predicted_max_displacement_m']:.1f} mm (stroke +-{1e3 * dg['stroke_m']:g} mm)")


def _main(args: argparse.Namespace) -> int:
    _check_options(args)
    _check_outputs(args)
    if args.simulate:
        if args.input is not None:
            raise IdentificationError("--simulate writes a synthetic test to --out; do not combine it with --input")
        params = ShakerParams.from_yaml(args.shaker) if args.shaker is not None else ShakerParams()
        if args.amplitude is not None and args.amplitude > params.amplifier_max_v:
            raise IdentificationError(f"--amplitude {args.amplitude:g} V: above the amplifier's input "
                                      f"(amplifier_max_v {params.amplifier_max_v:g} V); a test drive stays within it")
        t0 = time.perf_counter()
        data = simulate_test(params, duration_s=args.duration, noise=args.noise, seed=args.seed, fs_hz=args.fs,
                             stroke_mode=args.stroke_mode, amplitude_v=args.amplitude, bandwidth_hz=args.bandwidth)
        write_test(args.out, data)
        print(f"wrote {args.out}: {args.duration:g} s at {args.fs:g} Hz, white-noise drive within "
              f"+-{args.amplitude or params.v_limit_v:g} V, noise {args.noise:g} (relative RMS on the acceleration), "
              f"stroke mode {args.stroke_mode} ({time.perf_counter() - t0:.1f} s)")
        return 0
    if args.input is None:
        raise IdentificationError("--input is required (or --simulate to write a synthetic test)")
    source: str | Path | ShakerTestRecord = args.input
    if args.daq is not None:
        source = read_test(args.input, moving_mass_kg=args.mass, daq_spec=_daq_block(args.daq))
    res = identify(source, segment_samples=args.segment, f_min_hz=args.f_min, f_max_hz=args.f_max,
                   moving_mass_kg=args.mass, stroke_m=args.stroke, v_limit_v=args.v_limit,
                   delay_samples=args.delay_samples)
    _print_summary(res)
    if args.shaker is not None:  # the model the lab expects: name what the fit moved far from it
        for msg in class_warnings(res.params, str(args.input), ShakerParams.from_yaml(args.shaker)):
            warnings.warn(msg, DistortionWarning, stacklevel=1)
    # The figure first: a --plot that cannot be written fails before shaker.yaml exists.
    if args.plot is not None:
        try:
            plot_frf(res.frf, res.fit, args.plot, title=f"Actuator FRF G_A from {args.input.name}")
        except (OSError, ValueError) as exc:
            raise IdentificationError(f"--plot {args.plot}: cannot write the figure ({exc}); nothing written") from None
    res.params.to_yaml(args.out, uncertainty=res.uncertainty())
    print(f"wrote {args.out} (moving_mass_kg={res.params.moving_mass_kg:g}, stroke_m={res.params.stroke_m:g}, "
          f"v_limit_v={res.params.v_limit_v:g} from the options; latency_s={res.params.latency_s:.4g} and the "
          "uncertainty: block from the fit)")
    if args.plot is not None:
        print(f"wrote {args.plot}")
    if args.report is not None:
        atomic_write_json(args.report, res.to_dict())
        print(f"wrote {args.report}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 for bad input, with ``error: ...``)."""
    args = _parser().parse_args(argv)
    error: Exception | None = None
    code = 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DistortionWarning)
        try:
            code = _main(args)
        except (ValueError, OSError) as exc:  # IdentificationError, bad YAML, bad options, unwritable paths
            error = exc
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    raise SystemExit(main())
