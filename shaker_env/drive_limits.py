"""Smooth drives: a slew-rate limit and a band edge, as the QP enforces them and as a drive is checked.

The ``limits:`` section of a config (``limits.max_slew_v_per_s``, default :data:`DEFAULT_MAX_SLEW_V_PER_S`,
``null`` the explicit opt-out; ``limits.f_max_hz``, off by default) asks for drives an amplifier and a
model identified up to a band edge are comfortable with:

- **slew**: ``|V_{i+1} - V_i| * fs <= max_slew_v_per_s`` on consecutive samples, the jump from the 0 V
  before the drive and back to 0 V after it included. In the QP (:mod:`shaker_env.qp`) these are
  ``2 (n - 1)`` sparse linear rows.
- **band**: the drive is a cubic spline with knots every ``KNOT_SPACING_REL / f_max_hz`` seconds,
  ``V = B u`` on the sparse B-spline basis ``B`` (4 non-zeros a row, :func:`band_basis`), the same
  re-parametrisation :mod:`shaker_env.score` uses for the action hold. The knots' Nyquist rate is then
  ``f_max_hz / (2 KNOT_SPACING_REL)`` (2/3 of ``f_max_hz``) and the spline's images above
  ``f_max_hz`` are attenuated by ``sinc^4``: at most ``(sinc(0.75) / sinc(0.25))^4 = 1.2 %`` of the
  amplitude of the in-band content that makes them, so the drive's power above ``f_max_hz`` stays
  below :data:`BAND_POWER_TOLERANCE` of its total (checked, :func:`check_drive`). Dense spectral
  constraints over tens of thousands of samples would make the QP unaffordable; the basis makes it
  smaller (the drive has ``n f_max_hz / (0.75 fs)`` unknowns instead of ``n``).

With either limit on, the drive's first and last samples are 0 V (equality rows of the QP, or the
band's basis), so a generator starts and stops without a step whatever ramps ``export`` adds.
:class:`DriveLimits` itself (the solver's argument) is off unless given: the default lives in the config.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

#: knot spacing of the band's spline basis, in units of 1 / f_max_hz (see the module docstring)
KNOT_SPACING_REL = 0.75
#: largest share of a drive's power (DC included) allowed above ``f_max_hz`` by :func:`check_drive`
BAND_POWER_TOLERANCE = 1e-3
#: ``limits.max_slew_v_per_s`` of a config that does not set it, V/s: a one-sample kick from 0 V is gone and
#: the optimum pays at most 0.5 % RMSE for it on every Table 1 experiment (``scripts/compare.py``, the
#: README's Table 1 paragraph; ``scripts/drive_limits_cost.py`` for 1571-100 V/s)
DEFAULT_MAX_SLEW_V_PER_S = 500.0
#: relative tolerance on the slew limit in :func:`check_drive` (the QP's feasibility tolerance and the
#: safety scaling afterwards leave the limit exceeded by round-off at most)
SLEW_TOLERANCE_REL = 1e-3


class DriveLimitError(ValueError):
    """A drive breaks a requested slew or band limit (beyond the stated tolerance)."""


@dataclass(frozen=True)
class DriveLimits:
    """The requested smoothness of a drive.

    Attributes:
        max_slew_v_per_s: largest ``|dV/dt|`` between consecutive samples, V/s (None: no limit).
        f_max_hz: band edge of the drive, Hz (None: no band limit).
    """

    max_slew_v_per_s: float | None = None
    f_max_hz: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_slew_v_per_s", "f_max_hz"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"limits.{name}: expected a finite value > 0 (or None: off), got {value!r}")

    @property
    def active(self) -> bool:
        """True when either limit is set."""
        return self.max_slew_v_per_s is not None or self.f_max_hz is not None

    @classmethod
    def from_config(cls, section: Any) -> DriveLimits:
        """From a config's ``limits`` section (an object or dict with the two keys), or None."""
        if section is None:
            return cls()
        get = section.get if isinstance(section, dict) else lambda k, d=None: getattr(section, k, d)
        return cls(get("max_slew_v_per_s"), get("f_max_hz"))

    def to_dict(self) -> dict[str, float | None]:
        """JSON-ready form."""
        return {"max_slew_v_per_s": self.max_slew_v_per_s, "f_max_hz": self.f_max_hz}


def check_band(limits: DriveLimits, fs_hz: float) -> None:
    """Raise ``ValueError`` when ``f_max_hz`` is not below the Nyquist rate or too low for the basis."""
    if limits.f_max_hz is not None and not limits.f_max_hz < fs_hz / 2:
        raise ValueError(f"limits.f_max_hz: {limits.f_max_hz:g} Hz is not below the Nyquist rate "
                         f"({fs_hz / 2:g} Hz at {fs_hz:g} Hz)")


def band_basis(n_samples: int, fs_hz: float, f_max_hz: float, zero_ends: bool = True) -> sp.csc_matrix:
    """The sparse cubic B-spline basis ``B`` (``n_samples`` x m) of drives band-limited to ``f_max_hz``.

    Knots are uniform over the drive, spaced at least ``KNOT_SPACING_REL / f_max_hz`` s (clamped at the
    ends). With ``zero_ends`` the first and last basis functions (the only ones non-zero on the first
    and last sample) are left out, so every ``B u`` is 0 V there.
    """
    from scipy.interpolate import BSpline

    if n_samples < 2:
        raise ValueError(f"band_basis: need at least 2 samples, got {n_samples}")
    span_s = (n_samples - 1) / fs_hz
    intervals = max(1, int(np.floor(span_s * f_max_hz / KNOT_SPACING_REL)))
    inner = np.linspace(0.0, span_s, intervals + 1)
    knots = np.concatenate([[0.0] * 3, inner, [span_s] * 3])
    t = np.minimum(np.arange(n_samples) / fs_hz, span_s)
    basis = sp.csc_matrix(BSpline.design_matrix(t, knots, 3))
    if zero_ends:
        basis = basis[:, 1:-1]
    return basis.tocsc()


def slew_rows(n_samples: int) -> sp.csr_matrix:
    """The ``(n - 1) x n`` first-difference matrix ``D``: ``(D V)_i = V_{i+1} - V_i``."""
    return sp.diags([-np.ones(n_samples - 1), np.ones(n_samples - 1)], [0, 1],
                    shape=(n_samples - 1, n_samples), format="csr")


def power_above(drive_v: np.ndarray, fs_hz: float, f_hz: float) -> float:
    """Share of the drive's power (its DFT, DC included) at frequencies above ``f_hz``."""
    v = np.asarray(drive_v, dtype=float)
    power = np.abs(np.fft.rfft(v)) ** 2
    total = float(power.sum())
    if total <= 0:
        return 0.0
    freqs = np.fft.rfftfreq(v.size, 1.0 / fs_hz)
    return float(power[freqs > f_hz].sum() / total)


def max_slew_v_per_s(drive_v: np.ndarray, fs_hz: float, from_rest: bool = True) -> float:
    """``max |V_{i+1} - V_i| * fs`` (V/s); ``from_rest``: with the 0 V before and after the drive."""
    v = np.asarray(drive_v, dtype=float)
    if from_rest:
        v = np.concatenate([[0.0], v, [0.0]])
    return float(np.max(np.abs(np.diff(v))) * fs_hz) if v.size > 1 else 0.0


def check_drive(drive_v: np.ndarray, fs_hz: float, limits: DriveLimits, *, what: str = "the drive",
                raise_error: bool = True) -> dict[str, Any]:
    """Check ``drive_v`` against ``limits`` within the stated tolerances; returns what was measured.

    Tolerances: the slew within ``1 + SLEW_TOLERANCE_REL`` of the limit (the jumps from and to 0 V
    included), at most :data:`BAND_POWER_TOLERANCE` of the power above ``f_max_hz``, first and last
    samples within 1e-6 V of 0 V.

    Returns:
        ``{"limits": ..., "max_slew_v_per_s", "power_above_f_max", "first_v", "last_v", "ok"}``.

    Raises:
        DriveLimitError: with ``raise_error``, when a limit is broken (naming ``what`` and the limit).
    """
    v = np.asarray(drive_v, dtype=float)
    out: dict[str, Any] = {"limits": limits.to_dict(), "max_slew_v_per_s": max_slew_v_per_s(v, fs_hz),
                           "power_above_f_max": None, "first_v": float(v[0]), "last_v": float(v[-1]),
                           "slew_tolerance_rel": SLEW_TOLERANCE_REL, "band_power_tolerance": BAND_POWER_TOLERANCE}
    problems = []
    if limits.max_slew_v_per_s is not None and out["max_slew_v_per_s"] > limits.max_slew_v_per_s * (1 + SLEW_TOLERANCE_REL):
        problems.append(f"slews at {out['max_slew_v_per_s']:.4g} V/s, beyond limits.max_slew_v_per_s "
                        f"{limits.max_slew_v_per_s:g} V/s")
    if limits.f_max_hz is not None:
        out["power_above_f_max"] = power_above(v, fs_hz, limits.f_max_hz)
        if out["power_above_f_max"] > BAND_POWER_TOLERANCE:
            problems.append(f"has {100 * out['power_above_f_max']:.3g} % of its power above limits.f_max_hz "
                            f"{limits.f_max_hz:g} Hz (at most {100 * BAND_POWER_TOLERANCE:g} %)")
    if limits.active and max(abs(out["first_v"]), abs(out["last_v"])) > 1e-6:
        problems.append(f"starts at {out['first_v']:.4g} V and ends at {out['last_v']:.4g} V (0 V expected)")
    out["ok"] = not problems
    if problems and raise_error:
        raise DriveLimitError(f"{what} " + "; ".join(problems))
    return out
