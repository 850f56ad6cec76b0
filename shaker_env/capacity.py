"""Can the shaker follow this reference at all? The optimum's achievable error, said plainly.

:func:`capacity` solves the constrained optimum once (:func:`shaker_env.qp.solve_optimal`: the
least-squares drive under the voltage and stroke limits, the physical limit no method beats) and
compares it with the reference. The reference is *beyond the shaker's capacity* when even the
optimum

- misses one of the paper's acceptance bands (r <= 0.2, e <= 0.35, c >= 0.8; Section 5.1.1), or
- leaves an error a structural-dynamics user would not accept as a replication: its RMSE is more
  than :data:`RELATIVE_RMSE_LIMIT` (10 %) of the reference's RMS *and* more than the error
  tolerance of the run (``tolerance_n``, the paper's 10 N: the OPR's band).

The second criterion is needed because the paper's r (Eq. 3) compares only the two signals' RMS
values (their energy), not the error: an optimum that clips the strongest, slowest content but
follows the rest keeps r small while tens of newtons remain (Table 1's exp16, 38 N of 223 N RMS,
r = 0.055; the paper itself puts exp04 and exp16 beyond the shaker's +-400 N). The relative RMS
error (RMSE / RMS of the reference) is the usual convergence measure of drive-file iteration, 10 %
its usual bound; the absolute gate keeps a small reference whose residual stays within the
tolerance asked for (exp13: 4.2 N of 27.5 N) within capacity. Then no training will be
accepted, and :func:`message` says so with the achievable RMSE and the frequency band holding
most of the error the optimum cannot remove (typically the slow content: the stroke allows only
``m_A w^2 x 0.08 m`` of force at angular frequency ``w``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from shaker_env.metrics import ACCEPTANCE, evaluate
from shaker_env.model import ShakerModel

#: The paper's band on r (Eq. 3), the first criterion of "beyond capacity".
R_LIMIT = ACCEPTANCE["r"][1]
#: The bound on the optimum's relative RMS error, RMSE / RMS of the reference (with RMSE > tolerance_n).
RELATIVE_RMSE_LIMIT = 0.10
#: The name of that criterion in ``failed``.
RELATIVE_RMSE = "relative_rmse"


def fault_band_hz(residual_n: np.ndarray, fs_hz: float, share: float = 0.8) -> tuple[float, float, float]:
    """The narrowest octave-aligned band holding ``share`` of the residual's energy (DC aside).

    Returns ``(f_lo_hz, f_hi_hz, share_in_band)``: the band's edges (octaves of 1 Hz: ..., 0.25, 0.5,
    1, 2, ... Hz) and the fraction of the residual's AC energy inside.
    """
    res = np.asarray(residual_n, dtype=float)
    power = np.abs(np.fft.rfft(res - res.mean())) ** 2
    freqs = np.fft.rfftfreq(res.size, 1.0 / fs_hz)
    power, freqs = power[1:], freqs[1:]
    total = float(power.sum())
    if total <= 0 or freqs.size == 0:
        return 0.0, 0.0, 0.0
    octave = np.floor(np.log2(freqs)).astype(int)
    lo_oct, hi_oct = int(octave.min()), int(octave.max())
    energy = np.array([power[octave == k].sum() for k in range(lo_oct, hi_oct + 1)]) / total
    best = (lo_oct, hi_oct, 1.0)
    for width in range(1, energy.size + 1):
        sums = np.convolve(energy, np.ones(width), mode="valid")
        k = int(np.argmax(sums))
        if sums[k] >= share:
            best = (lo_oct + k, lo_oct + k + width - 1, float(sums[k]))
            break
    f_lo, f_hi = 2.0 ** best[0], min(2.0 ** (best[1] + 1), fs_hz / 2)
    return float(f_lo), float(f_hi), best[2]


def capacity(model: ShakerModel, reference_n: np.ndarray, *, fs_hz: float | None = None,
             v_max_v: float | None = None, tolerance_n: float = 10.0, tolerance: float = 1e-6,
             solve: Callable[..., Any] | None = None) -> dict[str, Any]:
    """The optimum's achievable error on ``reference_n`` and whether it is beyond the shaker.

    Args:
        model: the shaker model (its limits bound the optimum).
        reference_n: the prepared (zero-mean, padded) reference, N.
        fs_hz: its rate, Hz (default: the model's).
        v_max_v: the drive bound, V (default: the shaker's limit).
        tolerance_n: the run's error tolerance, N (``tolerance_n`` of the config; the OPR's band): an
            optimum RMSE below it is never "beyond capacity" by the relative criterion.
        tolerance: the QP's tolerance (1e-6: fast, plenty for a verdict).
        solve: the optimum's solver (default :func:`shaker_env.qp.solve_optimal`), for tests or a cheaper bound.

    Returns:
        A JSON-ready dict: ``optimum_rmse_n``, ``reference_rms_n``, ``optimum_r``, ``optimum_e``,
        ``optimum_c``, ``optimum_opr_pct``, ``optimum_relative_rmse`` (RMSE / reference RMS),
        ``relative_rmse_limit``, ``tolerance_n``, ``optimum_offset_n``, ``beyond_capacity``,
        ``failed`` (the criteria missed: ``"r"``, ``"e"``, ``"c"`` for the bands of
        :data:`shaker_env.metrics.ACCEPTANCE`, :data:`RELATIVE_RMSE` for the relative error),
        ``band_hz`` ([lo, hi], where most of the optimum's residual lies), ``band_share`` and ``solve_s``.
    """
    if solve is None:
        from shaker_env.qp import solve_optimal as solve
    ref = np.asarray(reference_n, dtype=float)
    fs = float(fs_hz if fs_hz is not None else model.fs_hz)
    t0 = time.perf_counter()
    sol = solve(model, ref, v_max_v=v_max_v, tolerance=tolerance)
    compared = ref + float(sol.offset_n)
    m = evaluate(compared, sol.force_n, tolerance_n=tolerance_n, fs_hz=fs)
    failed = [k for k, (op, limit) in ACCEPTANCE.items()
              if not (m[k] <= limit if op == "<=" else m[k] >= limit)]
    rms_n = float(np.sqrt(np.mean(compared**2)))
    relative = float(m["rmse_n"]) / rms_n if rms_n > 0 else float("inf")
    if relative > RELATIVE_RMSE_LIMIT and float(m["rmse_n"]) > tolerance_n:
        failed.append(RELATIVE_RMSE)
    lo, hi, share = fault_band_hz(compared - sol.force_n, fs)
    return {
        "optimum_rmse_n": float(m["rmse_n"]),
        "reference_rms_n": rms_n,
        "optimum_relative_rmse": relative,
        "relative_rmse_limit": RELATIVE_RMSE_LIMIT,
        "tolerance_n": float(tolerance_n),
        "optimum_r": float(m["r"]),
        "optimum_e": float(m["e"]),
        "optimum_c": float(m["c"]),
        "optimum_opr_pct": float(m["opr_pct"]),
        "optimum_offset_n": float(sol.offset_n),
        "beyond_capacity": bool(failed),
        "failed": failed,
        "band_hz": [lo, hi],
        "band_share": share,
        "solve_s": time.perf_counter() - t0,
    }


def message(cap: dict[str, Any]) -> str:
    """One plain sentence about ``cap`` (from :func:`capacity`): beyond the shaker's capacity, or within it."""
    lo, hi = cap["band_hz"]
    rms = cap["reference_rms_n"]
    relative = cap.get("optimum_relative_rmse", cap["optimum_rmse_n"] / rms if rms > 0 else float("inf"))
    achievable = (f"the best drive the shaker can play (the constrained optimum) leaves "
                  f"{cap['optimum_rmse_n']:.3g} N RMS of the reference's {rms:.3g} N "
                  f"({100 * relative:.1f} %; r = {cap['optimum_r']:.3f}, e = {cap['optimum_e']:.3f}, "
                  f"c = {cap['optimum_c']:.3f})")
    if not cap["beyond_capacity"]:
        return f"within the shaker's capacity: {achievable}"
    reasons = []
    bands = [f"{k} {ACCEPTANCE[k][0]} {ACCEPTANCE[k][1]:g}" for k in cap["failed"] if k in ACCEPTANCE]
    if bands:
        reasons.append(f"outside the paper's band(s) {', '.join(bands)}")
    if RELATIVE_RMSE in cap["failed"]:
        limit = cap.get("relative_rmse_limit", RELATIVE_RMSE_LIMIT)
        tol = cap.get("tolerance_n")
        reasons.append(f"an error above {100 * limit:g} % of the reference's RMS"
                       + (f" and above the {tol:g} N tolerance" if tol is not None else ""))
    return (f"beyond the shaker's capacity: {achievable}, {' and '.join(reasons)}; "
            f"{100 * cap['band_share']:.0f} % of what it cannot follow lies in {lo:.3g}-{hi:.3g} Hz "
            "(too slow or too strong for the stroke and voltage there); no drive can come closer than the optimum")


#: what each of the two verdicts answers (they are different questions, reported side by side)
ACCEPTED_MEANS = "r, e and c of this drive within the paper's bands (Section 5.1.1): energy, error over peak, shape"
CAPACITY_MEANS = ("whether even the constrained optimum (the best drive the shaker can play) replicates the "
                  "reference: the paper's bands and an error within 10 % of its RMS or the tolerance")


def verdicts(metrics: dict[str, Any], cap: dict[str, Any] | None) -> dict[str, Any]:
    """The two verdicts, computed and worded one way for every method (summary, ``report.md``, ``measured.json``).

    ``accepted`` is about *this drive* (the paper's r, e, c bands, :func:`shaker_env.metrics.accepted`);
    the capacity verdict is about *the reference* (can the optimum replicate it? :func:`capacity`). A drive
    can be accepted by the bands while the reference is beyond the shaker: the bands compare the signals'
    energy and shape, not the error left, so the wording names each verdict's subject.

    Args:
        metrics: the drive's metrics (``r``, ``e``, ``c``; ``accepted`` when present).
        cap: :func:`capacity`'s dict for the reference, or None (not checked).

    Returns:
        JSON-ready: ``accepted`` (bool), ``failed_bands`` (the bands missed), ``beyond_capacity`` (bool, or
        None when not checked), ``optimum_rmse_n`` (or None), ``accepted_means``, ``capacity_means`` and
        ``text``, the one line every method prints.
    """
    from shaker_env.metrics import accepted as bands_accepted

    failed = [k for k, (op, limit) in ACCEPTANCE.items()
              if k in metrics and not (metrics[k] <= limit if op == "<=" else metrics[k] >= limit)]
    ok = bool(metrics["accepted"]) if isinstance(metrics.get("accepted"), bool) else bands_accepted(metrics)
    beyond = None if not isinstance(cap, dict) else bool(cap.get("beyond_capacity"))
    drive = ("accepted: yes (this drive's r, e and c are within the paper's bands)" if ok else
             "accepted: no (this drive is outside the paper's band(s) "
             + ", ".join(f"{k} {ACCEPTANCE[k][0]} {ACCEPTANCE[k][1]:g}" for k in failed) + ")")
    if beyond is None:
        ref = "capacity: not checked"
    else:
        rms = cap.get("reference_rms_n", float("nan"))
        floor = (f"the optimum leaves {cap['optimum_rmse_n']:.3g} N RMS of its {rms:.3g} N"
                 f" ({100 * cap['optimum_rmse_n'] / rms:.1f} %)" if rms and rms > 0 else
                 f"the optimum leaves {cap['optimum_rmse_n']:.3g} N RMS")
        if beyond:
            lo, hi = cap.get("band_hz", [float("nan")] * 2)[:2]
            ref = (f"capacity: the reference is beyond the shaker's capacity (even {floor}, mostly in "
                   f"{lo:.3g}-{hi:.3g} Hz)")
            if ok:
                ref += ("; the bands compare energy and shape, not the error left, so an accepted drive "
                        "is still no replication of it")
        else:
            ref = f"capacity: the reference is within the shaker's capacity ({floor})"
    return {"accepted": ok, "failed_bands": failed, "beyond_capacity": beyond,
            "optimum_rmse_n": None if beyond is None else float(cap["optimum_rmse_n"]),
            "accepted_means": ACCEPTED_MEANS, "capacity_means": CAPACITY_MEANS, "text": f"{drive}; {ref}"}
