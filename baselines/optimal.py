"""The constrained optimum: the best drive the linear shaker model allows (the physical limit).

For the linear model the best drive is the convex quadratic programme::

    minimise    sum_i (F_ref,i + b - F_i)^2            over the drive V (n samples) and the offset b
    subject to  s_{i+1} = A_d s_i + B_d V_i,  s_0 = 0  (the model's own ZOH matrices, state [x, v, a])
                F_i = m a_{i+1},  x_i = x_{i+1}-component  (the model's sample convention)
                |V_i| <= v_max,   |x_i| <= stroke
                s_n = 0                             (end at rest: the drive brakes the mass within the
                                                     reference's zero padding, see below)

End at rest: a drive file is played and then the DAQ stops at 0 V. Without the terminal constraint
the optimum freely parks the mass off centre with a DC voltage (a held displacement costs no force)
and stopping it then kicks the structure with the free response (238 N on exp13). With ``s_n = 0``
the state after the last sample is zero, so 0 V from then on keeps the shaker at rest exactly. The
problem stays convex and feasible (the zero drive satisfies every constraint).

It is written over the state-space equations as a sparse QP and solved by Clarabel's interior-point
method. The states are scaled to their typical magnitudes (0.05 m, 0.5 m/s, 10 m/s^2) and the force
to 100 N; unscaled, the interior-point iterations stall short of the optimum. The solution comes with
a certificate (status, primal and dual objectives, their gap, KKT residuals recomputed here from the
returned primal-dual pair) that ends up in ``metrics.json``.

The voltage bound defaults to the amplifier limit ``ShakerParams.v_limit_v`` (5 V for the APS 400):
the optimum is the limit of the *device*, so every other method (e.g. the trainer at 3.7 V) is
compared with what the shaker could do at best. A bound above the amplifier limit is capped at it.

CLI: ``python -m baselines.optimal --config configs/exp13.yaml``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp

from baselines.common import (
    STROKE_MARGIN,
    check_reference,
    history_entry,
    log_row,
    rerun_logger,
    usable_stroke_m,
    voltage_bound,
)
from ilc_trainer.config import Config
from ilc_trainer.outputs import RunResult
from shaker_env.limits import Runout, StrokeError, make_safe
from shaker_env.metrics import best_offset_n
from shaker_env.model import ShakerModel

#: typical magnitudes of the states [x (m), v (m/s), a (m/s^2)] the QP is scaled by
STATE_SCALES: tuple[float, float, float] = (0.05, 0.5, 10.0)
#: typical force magnitude the QP's residuals are scaled by, N
FORCE_SCALE_N: float = 100.0
#: statuses accepted as a solution (anything else raises :class:`OptimalSolveError`)
ACCEPTED_STATUSES: tuple[str, ...] = ("Solved", "AlmostSolved")


class OptimalSolveError(RuntimeError):
    """The QP solver did not reach an (almost) optimal point; the message carries its status."""


@dataclass
class QPProblem:
    """The sparse QP in Clarabel's form: minimise ``0.5 x'Px`` s.t. ``Ax + s = b``, ``s in K``.

    Variables ``x = [V (n), z (3n), e (n), b/FORCE_SCALE_N (1 if the offset is optimised)]``: the drive,
    the scaled states after each sample, the scaled force errors ``e = (F - F_ref - b) / FORCE_SCALE_N``
    and the scaled offset. The objective is ``sum(e^2)``; keeping the errors as variables (rather than
    expanding the square, which adds a large constant) makes the solver's relative duality gap a
    statement about the error itself, also when the optimum is close to zero.
    """

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    cones: list[Any]
    n_samples: int
    optimise_offset: bool
    end_at_rest: bool = False

    @property
    def n_equalities(self) -> int:
        """Rows of the zero cone (dynamics, error definitions, terminal state); the box rows follow."""
        return 4 * self.n_samples + (3 if self.end_at_rest else 0)

    def drive_v(self, x: np.ndarray) -> np.ndarray:
        """The drive samples (V) of a solution vector ``x``."""
        return x[: self.n_samples].copy()

    def states(self, x: np.ndarray) -> np.ndarray:
        """Unscaled states ``(n, 3)`` after each sample from a solution vector ``x``."""
        n = self.n_samples
        return x[n:4 * n].reshape(n, 3) * np.asarray(STATE_SCALES)

    def offset_n(self, x: np.ndarray) -> float:
        """The offset ``b`` (N) from a solution vector ``x`` (0 when not optimised)."""
        return float(x[5 * self.n_samples] * FORCE_SCALE_N) if self.optimise_offset else 0.0


@dataclass
class OptimalSolution:
    """The optimum and its certificate.

    Attributes:
        drive_v: the handed-out drive (within +-v_max and keeping |x| <= stroke exactly), V.
        offset_n: the reference offset b, N (least-squares optimal for ``drive_v``).
        force_n: ``model.simulate(drive_v).force_n``, N.
        displacement_m: ``model.simulate(drive_v).displacement_m``, m.
        qp_force_n: the force implied by the QP's own state variables, N (before clipping).
        qp_displacement_m: the displacement implied by the QP's states, m (before clipping).
        qp_drive_v: the solver's drive before the tolerance-level clipping, V.
        runout: the free response after ``drive_v`` ends (:func:`shaker_env.limits.make_safe`).
        certificate: solver status, objectives, duality gap, residuals, violations (JSON-ready).
        build_s: time to assemble the QP (scipy.sparse), s.
        solve_s: time of the interior-point solve (Clarabel set-up, factorisations, iterations), s.
    """

    drive_v: np.ndarray
    offset_n: float
    force_n: np.ndarray
    displacement_m: np.ndarray
    qp_force_n: np.ndarray
    qp_displacement_m: np.ndarray
    qp_drive_v: np.ndarray
    runout: Runout
    certificate: dict[str, Any] = field(default_factory=dict)
    build_s: float = 0.0
    solve_s: float = 0.0

    @property
    def rmse_n(self) -> float:
        """RMSE of the handed-out drive against ``reference + offset``, N."""
        return float(self.certificate["rmse_n"])


def build_qp(model: ShakerModel, reference_n: np.ndarray, v_max_v: float, stroke_m: float,
             optimise_offset: bool = True, end_at_rest: bool = True) -> QPProblem:
    """Assemble the scaled sparse QP of the module docstring from ``model.ad`` and ``model.bd[:, 0]``.

    Args:
        model: the shaker (its ZOH matrices, moving mass and sampling rate are used as they are).
        reference_n: the force to replicate, N (``n`` samples; the initial state is zero).
        v_max_v: drive bound, V.
        stroke_m: displacement bound, m.
        optimise_offset: add the reference offset ``b`` as a free variable.
        end_at_rest: add the terminal constraint ``s_n = 0`` (3 equality rows).
    """
    ref = check_reference(reference_n)
    n = ref.size
    d = np.asarray(STATE_SCALES)
    a_s = model.ad / d[:, None] * d[None, :]  # D^-1 A D: dynamics of the scaled states
    b_s = model.bd[:, 0] / d
    c = model.params.moving_mass_kg * d[2] / FORCE_SCALE_N  # scaled force per scaled acceleration
    n_x = 5 * n + (1 if optimise_offset else 0)
    k = np.arange(n)
    i_z = n + 3 * k  # column of z_{k+1}[0]
    i_e = 4 * n + k

    rows, cols, vals = [], [], []
    # Dynamics z_{k+1} - As z_k - Bs V_k = 0 for k = 0..n-1 (z_0 = 0 drops the As term at k = 0).
    for j in range(3):
        r = 3 * k + j
        rows += [r, r]
        cols += [i_z + j, k]
        vals += [np.ones(n), np.full(n, -b_s[j])]
        for col in range(3):
            if a_s[j, col] != 0.0:
                rows.append(r[1:])
                cols.append(i_z[:-1] + col)
                vals.append(np.full(n - 1, -a_s[j, col]))
    # Errors e_k - c z_{k+1}[2] + b_s = -F_ref,k / FORCE_SCALE_N (force_n[k] = m a at state k + 1).
    r = 3 * n + k
    rows += [r, r]
    cols += [i_e, i_z + 2]
    vals += [np.ones(n), np.full(n, -c)]
    if optimise_offset:
        rows.append(r)
        cols.append(np.full(n, n_x - 1))
        vals.append(np.ones(n))
    n_eq = 4 * n
    if end_at_rest:
        # Terminal state z_n = 0: with 0 V afterwards the shaker stays at rest.
        rows.append(n_eq + np.arange(3))
        cols.append(i_z[-1] + np.arange(3))
        vals.append(np.ones(3))
        n_eq += 3
    a_eq = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_eq, n_x))
    b_eq = np.concatenate([np.zeros(3 * n), -ref / FORCE_SCALE_N, np.zeros(n_eq - 4 * n)])

    # Box constraints as  +-V <= v_max  and  +-z_x <= stroke / scale.
    def select(idx: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((np.ones(idx.size), (np.arange(idx.size), idx)), shape=(idx.size, n_x))

    sel_v, sel_x = select(k), select(i_z)
    a_in = sp.vstack([sel_v, -sel_v, sel_x, -sel_x])
    b_in = np.concatenate([np.full(2 * n, v_max_v), np.full(2 * n, stroke_m / d[0])])

    p = sp.csc_matrix((np.full(n, 2.0), (i_e, i_e)), shape=(n_x, n_x))  # 0.5 x'Px = sum e^2
    return QPProblem(
        P=p, q=np.zeros(n_x), A=sp.vstack([a_eq, a_in]).tocsc(), b=np.concatenate([b_eq, b_in]),
        cones=[clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(4 * n)],
        n_samples=n, optimise_offset=optimise_offset, end_at_rest=end_at_rest,
    )


def _kkt_residuals(qp: QPProblem, x: np.ndarray, s: np.ndarray, z: np.ndarray) -> dict[str, float]:
    """Residuals of the KKT conditions recomputed from the primal-dual point (scaled units, inf-norms)."""
    p_full = qp.P + qp.P.T - sp.diags(qp.P.diagonal())
    px = p_full @ x
    z_in, s_in = z[qp.n_equalities:], s[qp.n_equalities:]
    return {
        "primal_residual": float(np.max(np.abs(qp.A @ x + s - qp.b))),
        "dual_residual": float(np.max(np.abs(px + qp.q + qp.A.T @ z))),
        "complementarity": float(abs(s_in @ z_in)),
        "cone_violation": float(max(0.0, -min(s_in.min(), z_in.min()))),
        "primal_objective": float(0.5 * x @ px + qp.q @ x),
        "dual_objective": float(-0.5 * x @ px - qp.b @ z),
    }


def solve_optimal(
    model: ShakerModel,
    reference_n: np.ndarray,
    *,
    v_max_v: float | None = None,
    stroke_m: float | None = None,
    optimise_offset: bool = True,
    end_at_rest: bool = True,
    tolerance: float = 1e-8,
    verbose: bool = False,
    max_threads: int = 0,
) -> OptimalSolution:
    """Solve the constrained optimum for ``reference_n`` on ``model``.

    Args:
        model: the shaker; its ``ad``/``bd`` define the QP's equality constraints.
        reference_n: the force to replicate, N (zero initial state: pad the reference with zeros).
        v_max_v: drive bound, V (default and cap: ``model.params.v_limit_v``).
        stroke_m: displacement bound, m (default and cap: ``model.params.stroke_m``); the QP keeps
            ``|x| <= (1 - STROKE_MARGIN) * stroke_m`` (see :data:`baselines.common.STROKE_MARGIN`).
        optimise_offset: also optimise the reference offset ``b`` (else ``b = 0``).
        end_at_rest: constrain the state after the last sample to zero, so that stopping the drive
            there leaves the shaker at rest (see the module docstring).
        tolerance: Clarabel's absolute and relative duality-gap and feasibility tolerance.
        verbose: print Clarabel's iteration log.
        max_threads: threads for Clarabel (0: its choice; the QDLDL factorisation is serial).

    Returns:
        An :class:`OptimalSolution`. The handed-out drive is the solver's drive clipped to +-v_max and,
        if the solver's tolerance left the stroke (drive or run-out) exceeded by a hair, scaled down until
        ``|x| <= stroke`` exactly (:func:`shaker_env.limits.make_safe`; the model is linear from rest);
        metrics come from re-simulating that drive.

    Raises:
        ValueError: bad reference or bounds.
        OptimalSolveError: the solver ended without an (almost) optimal point.
    """
    ref = check_reference(reference_n)
    v_max = voltage_bound(model, v_max_v)
    stroke = usable_stroke_m(model, stroke_m)
    if not tolerance > 0:
        raise ValueError(f"tolerance: expected > 0, got {tolerance!r}")
    n = ref.size

    t0 = time.perf_counter()
    qp = build_qp(model, ref, v_max, stroke, optimise_offset, end_at_rest)
    t1 = time.perf_counter()
    # Iterative refinement of the KKT solves is off: on this well-scaled QP it roughly halves the
    # time with no loss of accuracy (the certificate below is recomputed independently). Should
    # the solver ever stop short without it, solve once more with it.
    for refine in (False, True):
        settings = clarabel.DefaultSettings()
        settings.verbose = verbose
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = float(tolerance)
        settings.direct_solve_method = "qdldl"
        settings.max_threads = int(max_threads)
        settings.iterative_refinement_enable = refine
        solver = clarabel.DefaultSolver(qp.P, qp.q, qp.A, qp.b, qp.cones, settings)
        sol = solver.solve()
        status = str(sol.status).split(".")[-1]
        if status in ACCEPTED_STATUSES:
            break
    else:
        raise OptimalSolveError(f"Clarabel ended with status {status} after {sol.iterations} iterations "
                                f"(n = {n} samples, tolerance = {tolerance:g})")
    t2 = time.perf_counter()
    x, s, z = (np.asarray(v, dtype=float) for v in (sol.x, sol.s, sol.z))
    info = solver.get_info()

    states = qp.states(x)
    qp_drive = qp.drive_v(x)
    qp_force = model.params.moving_mass_kg * states[:, 2]
    qp_disp = states[:, 0].copy()

    # Hand out a drive that honours both limits exactly: clip the solver-tolerance overshoot of the
    # voltage, then scale the whole drive if the stroke is exceeded (linear from rest, so exact).
    try:
        safe = make_safe(model, qp_drive, v_max, stroke_m=stroke, stroke_share=1.0, headroom=1.0 - 1e-12,
                         max_tries=4)
    except StrokeError as exc:
        raise OptimalSolveError(f"the optimal drive still exceeds the stroke: {exc}") from None
    drive, scale, final = safe.drive_v, safe.scale, safe.sim
    offset = best_offset_n(ref, final.force_n) if optimise_offset else 0.0
    sse_final = float(np.sum((ref + offset - final.force_n) ** 2))

    kkt = _kkt_residuals(qp, x, s, z)
    sse_unit = FORCE_SCALE_N**2  # one scaled objective unit in N^2
    p_obj, d_obj = kkt["primal_objective"], kkt["dual_objective"]
    certificate: dict[str, Any] = {
        "solver": f"clarabel {getattr(clarabel, '__version__', '?')} (interior point, scaled sparse state-space QP)",
        "status": status,
        "iterations": int(sol.iterations),
        "iterative_refinement": bool(refine),
        "tolerance": float(tolerance),
        "objective": "sum_i (F_ref,i + b - F_i)^2, N^2",
        "primal_objective_n2": p_obj * sse_unit,
        "dual_objective_n2": d_obj * sse_unit,
        "duality_gap_n2": abs(p_obj - d_obj) * sse_unit,
        # relative to the larger objective, floored at one scaled unit (FORCE_SCALE_N^2 N^2) so that
        # a reference the shaker follows exactly (objective ~ 0) does not divide by zero
        "duality_gap_rel": abs(p_obj - d_obj) / max(abs(p_obj), abs(d_obj), 1.0),
        "primal_residual": kkt["primal_residual"],
        "dual_residual": kkt["dual_residual"],
        "complementarity": kkt["complementarity"],
        "cone_violation": kkt["cone_violation"],
        "solver_gap_rel": float(info.gap_rel),
        "solver_res_primal": float(info.res_primal),
        "solver_res_dual": float(info.res_dual),
        "residual_units": f"scaled: states by {list(STATE_SCALES)} (m, m/s, m/s^2), force by {FORCE_SCALE_N:g} N",
        "qp_rmse_n": float(np.sqrt(max(p_obj, 0.0) * sse_unit / n)),
        "rmse_n": float(np.sqrt(sse_final / n)),
        "qp_voltage_violation_v": float(max(0.0, np.max(np.abs(qp_drive)) - v_max)),
        "qp_stroke_violation_m": float(max(0.0, np.max(np.abs(qp_disp)) - stroke)),
        "drive_scale": float(scale),
        "end_at_rest": bool(end_at_rest),
        "qp_end_state": [float(v) for v in states[-1]],
        "v_max_v": v_max,
        "stroke_m": stroke / (1.0 - STROKE_MARGIN),
        "stroke_margin_rel": STROKE_MARGIN,
        "optimise_offset": bool(optimise_offset),
        "qp_offset_n": qp.offset_n(x),
        "n_variables": int(qp.P.shape[0]),
        "n_constraints": int(qp.A.shape[0]),
    }
    return OptimalSolution(
        drive_v=drive, offset_n=offset, force_n=final.force_n, displacement_m=final.displacement_m,
        qp_force_n=qp_force, qp_displacement_m=qp_disp, qp_drive_v=qp_drive, runout=safe.runout,
        certificate=certificate,
        build_s=t1 - t0, solve_s=t2 - t1,
    )


def run(config: Config) -> RunResult:
    """Solve the optimum for a config (``reference:``, ``shaker:``, ``optimal:``) as a :class:`RunResult`.

    ``RunResult.extra`` holds ``certificate`` (see :func:`solve_optimal`) and, flat for tables,
    ``solver_status``, ``duality_gap_rel``, ``primal_objective_n2``, ``dual_objective_n2``,
    ``build_s`` and ``solve_s``.
    """
    t0 = time.perf_counter()
    reference = config.build_reference()
    model = config.build_model()
    opt = config.optimal
    sol = solve_optimal(model, reference.force_n, v_max_v=opt.v_max, optimise_offset=opt.optimise_offset,
                        tolerance=opt.tolerance, end_at_rest=opt.end_at_rest)
    wall = time.perf_counter() - t0
    row = history_entry(0, reference.force_n, sol.offset_n, sol.force_n, wall, config.tolerance_n,
                        reference.fs_hz, peak_voltage_v=float(np.max(np.abs(sol.drive_v))),
                        peak_displacement_m=max(float(np.max(np.abs(sol.displacement_m))),
                                                sol.runout.peak_displacement_m),
                        runout_peak_force_n=sol.runout.peak_force_n)
    cert = sol.certificate
    extra = {
        "certificate": cert,
        "solver_status": cert["status"],
        "duality_gap_rel": cert["duality_gap_rel"],
        "primal_objective_n2": cert["primal_objective_n2"],
        "dual_objective_n2": cert["dual_objective_n2"],
        "build_s": sol.build_s,
        "solve_s": sol.solve_s,
        "v_max_v": cert["v_max_v"],
    }
    with rerun_logger(config, "optimal", cert["v_max_v"]) as log:  # one "iteration": the optimum
        log_row(log, row, row["rmse_n"], reference.force_n, sol.drive_v, sol.force_n, sol.displacement_m,
                reference.fs_hz)
    return RunResult(method="optimal", reference=reference, offset_n=sol.offset_n, drive_v=sol.drive_v,
                     force_n=sol.force_n, displacement_m=sol.displacement_m, history=[row], wall_s=wall,
                     best_iteration=0, extra=extra, runout=sol.runout)


def main(argv: list[str] | None = None) -> int:
    """``python -m baselines.optimal --config ...``: solve, write the run directory, print one line."""
    from ilc_trainer.cli_common import add_common_args, run_method_cli

    parser = argparse.ArgumentParser(prog="python -m baselines.optimal", description=__doc__.splitlines()[0])
    add_common_args(parser)

    def summary(result: RunResult, doc: dict[str, Any], run_dir: Any) -> str:
        cert = result.extra["certificate"]
        return (f"optimal: RMSE {doc['rmse_n']:.3f} N (ratio 1.000), OPR {doc['opr_pct']:.1f} %, "
                f"offset {result.offset_n:+.2f} N | {cert['status']} in {cert['iterations']} it, "
                f"gap {cert['duality_gap_rel']:.1e}, res p/d {cert['primal_residual']:.1e}/{cert['dual_residual']:.1e}, "
                f"solve {result.extra['solve_s']:.2f} s -> {run_dir}")

    return run_method_cli(parser.parse_args(argv), "optimal", lambda config, _dir: run(config), summary)


if __name__ == "__main__":
    raise SystemExit(main())
