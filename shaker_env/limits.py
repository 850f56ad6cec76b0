"""Making a drive safe to hand out, and what happens when it stops: the one implementation every method calls.

A drive file is played sample by sample and then the DAQ stops, holding 0 V. What the structure feels
then is the shaker's *free response* from the state the drive left it in (the "run-out"): a drive
that ends with the mass off centre or moving hands the structure an uncontrolled kick of up to a few
hundred newtons, and the mass may swing further out during the run-out than during the drive. So the
stroke check covers the drive *and* its run-out:

1. clip to ``+-v_max`` (never above the amplifier's ``v_limit_v``);
2. optionally (``brake_samples``) end at rest: correct the last samples of the drive by the smallest
   change that makes the state after the last sample exactly zero (:func:`brake`), so that 0 V from
   then on leaves the shaker at rest;
3. simulate the drive followed by ``runout_s`` of 0 V; if the displacement anywhere in it exceeds
   ``stroke_share x stroke``, scale the whole drive down (from rest the model is linear inside the
   stroke, so the displacement scales with the drive, and a drive that ends at rest still does) and
   check again.

:func:`make_safe` returns the safe drive with its simulation and run-out (:class:`SafeDrive`); the run-out's
:meth:`Runout.summary` is what ``metrics.json`` reports for every method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shaker_env.model import ShakerModel, SimResult

#: default share of the stroke a safe drive may use (a little rounding headroom)
SAFE_STROKE_SHARE = 0.999
#: default factor below the exact scale when a drive is scaled into the stroke
SAFE_HEADROOM = 0.999
#: the default run-out lasts until the free response has decayed to this fraction of its start
RUNOUT_DECAY = 1e-3
#: bounds of the default run-out, s (a nearly undamped shaker would otherwise ask for minutes)
RUNOUT_MIN_S, RUNOUT_MAX_S = 0.5, 10.0
#: relative margin planners keep below the stroke: the end-stop model steps sample by sample and differs
#: from the whole-signal filter by ~1e-10 m, and its contact damping acts at any penetration, so a drive
#: planned exactly at the stroke could touch the stop in an ``endstop`` simulation
STROKE_MARGIN = 1e-7


def check_reference(reference_n: np.ndarray, name: str = "reference_n") -> np.ndarray:
    """``reference_n`` as a finite 1-D float array of at least 2 samples, else a ``ValueError``."""
    ref = np.asarray(reference_n, dtype=float)
    if ref.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D force signal, got shape {ref.shape}")
    if ref.size < 2:
        raise ValueError(f"{name}: expected at least 2 samples, got {ref.size}")
    if not np.all(np.isfinite(ref)):
        raise ValueError(f"{name}: contains NaN or infinite samples")
    return ref


def usable_stroke_m(model: ShakerModel, stroke_m: float | None = None) -> float:
    """The displacement bound planners use: ``(1 - STROKE_MARGIN)`` x the stroke (at most the device's)."""
    if stroke_m is not None and (not np.isfinite(stroke_m) or stroke_m <= 0):
        raise ValueError(f"stroke_m: expected a finite stroke > 0 m, got {stroke_m!r}")
    stroke = model.params.stroke_m if stroke_m is None else min(stroke_m, model.params.stroke_m)
    return float(stroke * (1.0 - STROKE_MARGIN))


class StrokeError(RuntimeError):
    """A drive could not be scaled into the stroke (only possible for a strongly nonlinear plant)."""


@dataclass
class Runout:
    """The free response after a drive ends and the DAQ holds 0 V.

    Attributes:
        start_state: the state the drive ends in: ``[x (m), v (m/s), a (m/s^2)]`` then, with a latency,
            the drive samples still in the delay line (V).
        force_n: force on the structure during the run-out, N (sample ``k`` is ``k + 1`` samples after the end).
        displacement_m: moving-mass displacement during the run-out, m.
        fs_hz: sampling rate, Hz.
    """

    start_state: np.ndarray
    force_n: np.ndarray
    displacement_m: np.ndarray
    fs_hz: float

    @property
    def duration_s(self) -> float:
        """Length of the simulated run-out, s."""
        return self.force_n.size / self.fs_hz

    @property
    def peak_force_n(self) -> float:
        """Largest ``|force|`` during the run-out, N (0 for a drive that ends at rest)."""
        return float(np.max(np.abs(self.force_n))) if self.force_n.size else 0.0

    @property
    def peak_displacement_m(self) -> float:
        """Largest ``|displacement|`` during the run-out, m."""
        return float(np.max(np.abs(self.displacement_m))) if self.displacement_m.size else 0.0

    def summary(self) -> dict[str, float]:
        """The JSON-ready fields ``metrics.json`` reports (``runout_*`` and ``end_*``)."""
        x, v, a = (float(s) for s in self.start_state[:3])
        return {
            "runout_s": float(self.duration_s),
            "runout_peak_force_n": self.peak_force_n,
            "runout_peak_displacement_m": self.peak_displacement_m,
            "end_displacement_m": x,
            "end_velocity_m_s": v,
            "end_acceleration_m_s2": a,
            # the delay line's share of the run-out: drive still on its way to the coil when the DAQ stops
            "end_pending_voltage_v": float(np.max(np.abs(self.start_state[3:]))) if self.start_state.size > 3 else 0.0,
        }


@dataclass
class SafeDrive:
    """Result of :func:`make_safe`.

    Attributes:
        drive_v: the safe drive, V (same length as the input).
        sim: ``model.simulate(drive_v)``.
        runout: the free response after ``drive_v`` ends.
        scale: factor the clipped drive was multiplied by (1: nothing had to change).
        raw_peak_displacement_m: peak ``|x|`` over drive and run-out before scaling (after clipping), m.
        limit_m: the displacement bound that was enforced, m.
    """

    drive_v: np.ndarray
    sim: SimResult
    runout: Runout
    scale: float
    raw_peak_displacement_m: float
    limit_m: float

    @property
    def peak_displacement_m(self) -> float:
        """Peak ``|x|`` over the drive and its run-out, m."""
        return max(float(np.max(np.abs(self.sim.displacement_m))), self.runout.peak_displacement_m)


def default_runout_s(model: ShakerModel) -> float:
    """Time for the slowest mode of ``model`` to decay to :data:`RUNOUT_DECAY`, s (2.0 s for the APS 400).

    Bounded to ``[RUNOUT_MIN_S, RUNOUT_MAX_S]``.
    """
    sigma = float(np.min(-np.linalg.eigvals(model.a_c).real))
    t = np.log(1.0 / RUNOUT_DECAY) / sigma if sigma > 0 else np.inf
    return float(np.clip(t, RUNOUT_MIN_S, RUNOUT_MAX_S))


def runout_samples(model: ShakerModel, runout_s: float | None = None) -> int:
    """The run-out length in samples (``runout_s``, default :func:`default_runout_s`)."""
    if runout_s is None:
        runout_s = default_runout_s(model)
    if not np.isfinite(runout_s) or runout_s < 0:
        raise ValueError(f"runout_s: expected a finite duration >= 0 s, got {runout_s!r}")
    return int(round(runout_s * model.fs_hz))


def runout(model: ShakerModel, end_state: np.ndarray, runout_s: float | None = None) -> Runout:
    """The free response of ``model`` from ``end_state`` (e.g. ``SimResult.final_state``) under 0 V."""
    state = np.asarray(end_state, dtype=float)
    n = runout_samples(model, runout_s)
    if n == 0:
        return Runout(state.copy(), np.zeros(0), np.zeros(0), model.fs_hz)
    free = model.simulate(np.zeros(n), initial_state=state)
    return Runout(state.copy(), free.force_n, free.displacement_m, model.fs_hz)


def simulate_with_runout(model: ShakerModel, drive_v: np.ndarray,
                         runout_s: float | None = None) -> tuple[SimResult, Runout]:
    """``model.simulate(drive_v)`` and the run-out after it (no clipping, no scaling)."""
    sim = model.simulate(drive_v)
    return sim, runout(model, sim.final_state, runout_s)


def voltage_limit_v(model: ShakerModel, v_max_v: float | None = None, name: str = "v_max") -> float:
    """``v_max_v`` capped at the amplifier limit (default: the limit); a bad bound is a ``ValueError`` naming ``name``.

    A bound above ``params.v_limit_v`` would be meaningless because the model saturates there.
    """
    limit = float(model.params.v_limit_v)
    if v_max_v is None:
        return limit
    if not np.isfinite(v_max_v) or v_max_v <= 0:
        raise ValueError(f"{name}: expected a finite voltage bound > 0 V, got {v_max_v!r}")
    return float(min(v_max_v, limit))


def brake(model: ShakerModel, drive_v: np.ndarray, window_samples: int, v_max_v: float | None = None,
          max_passes: int = 8) -> np.ndarray:
    """``drive_v`` with its last ``window_samples`` corrected so that the shaker ends at rest.

    The state after the last sample is linear in the drive, ``s_n = s_n(V) + M dV`` with ``M`` the
    ``3 x window`` map ``[A^(k-1) b, ..., A b, b]`` of the model's own ZOH matrices (its linear twin),
    so the smallest correction (least squares in V) that makes ``s_n = 0`` is
    ``dV = -M' (M M')^-1 s_n``. Samples it would push past ``+-v_max`` are held at the bound and
    the rest re-solved. Afterwards 0 V keeps the shaker at rest: no run-out.

    Args:
        model: the plant (its linear twin's matrices are used; inside the stroke they are exact).
        drive_v: the drive, V (clipped to ``+-v_max`` first).
        window_samples: how many final samples may change (e.g. the reference's zero padding).
        v_max_v: voltage bound, V (default and cap: ``params.v_limit_v``).
        max_passes: re-solves after holding saturated samples at the bound.

    Returns:
        The corrected drive (a new array). If the window cannot stop the mass within ``+-v_max``,
        the best correction found; check ``model.simulate(...).final_state``.
    """
    v_lim = voltage_limit_v(model, v_max_v)
    drive = np.clip(np.asarray(drive_v, dtype=float), -v_lim, v_lim)
    if not isinstance(window_samples, (int, np.integer)) or window_samples < 0:
        raise ValueError(f"window_samples: expected an integer >= 0, got {window_samples!r}")
    k = min(int(window_samples), drive.size)
    if k == 0:
        return drive
    linear = model.linear_twin()
    cols = np.empty((k, linear.n_states))
    c = linear.ss_b.copy()
    for i in range(k):  # cols[i] = A^i b: effect on s_n of a unit drive sample i samples before the end
        cols[i] = c
        c = linear.ss_a @ c
    m_all = cols[::-1].T  # column j <-> drive sample n - k + j
    # The states differ by orders of magnitude (m, m/s, m/s^2): normalise the rows before solving.
    row_scale = 1.0 / np.maximum(np.linalg.norm(m_all, axis=1), 1e-300)
    free = np.ones(k, dtype=bool)
    window = drive[drive.size - k:]  # a view: corrections land in ``drive``
    for _ in range(max_passes):
        s_end = linear.simulate(drive).final_state * row_scale
        m_free = m_all[:, free] * row_scale[:, None]
        if not free.any() or not np.any(s_end):
            break
        correction = -m_free.T @ np.linalg.lstsq(m_free @ m_free.T, s_end, rcond=None)[0]
        new = window[free] + correction
        over = np.abs(new) > v_lim
        window[free] = np.clip(new, -v_lim, v_lim)
        if not over.any():
            break
        idx = np.flatnonzero(free)
        free[idx[over]] = False  # hold these at the bound and re-solve with the others
    return drive


def make_safe(
    model: ShakerModel,
    drive_v: np.ndarray,
    v_max_v: float | None = None,
    *,
    brake_samples: int = 0,
    stroke_m: float | None = None,
    stroke_share: float = SAFE_STROKE_SHARE,
    headroom: float = SAFE_HEADROOM,
    runout_s: float | None = None,
    max_tries: int = 20,
    robust: Sequence[ShakerModel] = (),
) -> SafeDrive:
    """Clip ``drive_v`` to ``+-v_max`` and scale it until drive and run-out stay within the stroke.

    Args:
        model: the plant. A nonlinear (``"endstop"``) plant is checked on its linear twin first (fast,
            and exact inside the stroke), then on itself, which has the last word.
        drive_v: the drive, V (1-D).
        v_max_v: voltage bound, V (default and cap: ``params.v_limit_v``).
        brake_samples: if > 0, first make the drive end at rest by correcting its last
            ``brake_samples`` samples (:func:`brake`); 0 leaves the drive's ending as it is.
        stroke_m: the stroke to respect, m (default and cap: ``params.stroke_m``).
        stroke_share: share of ``stroke_m`` the displacement may reach.
        headroom: a scaled drive lands at ``headroom x`` the bound (1 - 1e-12: essentially on it).
        runout_s: run-out checked after the drive, s (default :func:`default_runout_s`; 0: none).
        max_tries: scalings per plant before giving up.
        robust: further plants (e.g. the corners of the identification's uncertainty) on which the drive and
            its run-out must stay within the stroke too; the drive is scaled until it does on all of them.

    Returns:
        A :class:`SafeDrive`; ``scale`` is 1 when the clipped drive was already safe.

    Raises:
        ValueError: a bad drive or bound.
        StrokeError: the drive could not be brought within the stroke.
    """
    volts = np.asarray(drive_v, dtype=float)
    if volts.ndim != 1 or volts.size == 0:
        raise ValueError(f"drive_v: expected a non-empty 1-D drive, got shape {volts.shape}")
    if not np.all(np.isfinite(volts)):
        raise ValueError("drive_v: contains NaN or infinite samples")
    if not 0 < stroke_share <= 1 or not 0 < headroom <= 1:
        raise ValueError(f"stroke_share and headroom: expected values in (0, 1], got {stroke_share!r}, {headroom!r}")
    if stroke_m is not None and (not np.isfinite(stroke_m) or stroke_m <= 0):
        raise ValueError(f"stroke_m: expected a finite stroke > 0 m, got {stroke_m!r}")
    v_lim = voltage_limit_v(model, v_max_v)
    stroke = model.params.stroke_m if stroke_m is None else min(float(stroke_m), model.params.stroke_m)
    limit = stroke_share * stroke

    drive = np.clip(volts, -v_lim, v_lim)
    if brake_samples:
        drive = brake(model, drive, brake_samples, v_lim)
    scale = 1.0
    raw_peak: float | None = None
    linear = model.linear_twin()
    plants = [p.linear_twin() for p in robust] + ([linear, model] if linear is not model else [model])
    for plant in plants:
        for _ in range(max_tries):
            sim, tail = simulate_with_runout(plant, drive, runout_s)
            peak = max(float(np.max(np.abs(sim.displacement_m))), tail.peak_displacement_m)
            if raw_peak is None:
                raw_peak = peak
            if peak <= limit:
                break
            factor = headroom * limit / peak
            drive *= factor
            scale *= factor
        else:
            raise StrokeError(f"make_safe: the drive still exceeds the stroke after {max_tries} scalings "
                              f"({peak:.9f} m > {limit:.9f} m)")
    return SafeDrive(drive, sim, tail, scale, float(raw_peak), float(limit))

