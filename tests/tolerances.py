"""Tolerances for comparing two computations (two readers, two solvers, two runs), from their own conditioning.

numpy and OpenBLAS pick their SIMD kernels by CPU, so two computations that agree to 1e-9 on one machine may
differ in the 6th digit on another wherever the problem amplifies the last bits (a fit, a QP). A test then
allows what the computation itself says it can resolve, never a habit number (issue 27):

- a fit: a small share of the 1-sigma it reports (differences far below the noise are not a different fit);
- a QP: its certificate's duality gap (each solution's objective is within its gap of the optimum);
- a sum or mean of n numbers (two summation orders): n eps of their size.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

#: two fits of the same data agree to this share of their reported 1-sigma
FIT_SHARE_OF_SIGMA = 0.01

EPS = float(np.finfo(float).eps)


def fit_tolerance(uncertainty: Mapping[str, float], name: str) -> float:
    """The absolute tolerance between two fits of ``name`` (same units), from the fit's reported 1-sigma."""
    return FIT_SHARE_OF_SIGMA * float(uncertainty[name])


def qp_objective_tolerance_n2(*certificates: Mapping[str, Any]) -> float:
    """How far the primal objectives (N^2) of solutions of the same QP may lie apart: the sum of their gaps.

    Each certified objective lies within its duality gap of the common optimum (the residuals are at the
    solver's tolerance, far below the gap here); the roundoff of evaluating the objective itself is added.
    """
    gaps = sum(float(c["duality_gap_n2"]) for c in certificates)
    scale = max(abs(float(c["primal_objective_n2"])) for c in certificates)
    return gaps + roundoff(scale, max(int(c["n_variables"]) for c in certificates))


def roundoff(scale: float, n_terms: int) -> float:
    """A bound on float64 roundoff over ``n_terms`` accumulated operations on numbers of size ``scale``.

    Summation order changes with the SIMD width; its worst-case error grows as n * eps, the typical one as
    sqrt(n) * eps: n * eps is the bound used, so a test holds whichever kernel the CPU dispatches.
    """
    return float(n_terms) * EPS * float(scale)


def handed_out_tolerance_n2(certificate: Mapping[str, Any], force_change_n: float) -> float:
    """How far the error (N^2) of a drive made from a QP's solution may lie from the QP's optimum.

    ``force_change_n``: the 2-norm of what making the drive (clipping, scaling) changed in its force. The
    drive is feasible, so its error is >= the optimum >= the dual objective; and by the triangle inequality
    it is <= (sqrt(primal objective) + force_change_n)^2. The tolerance spans both sides.
    """
    p, d = float(certificate["primal_objective_n2"]), float(certificate["dual_objective_n2"])
    upper = (np.sqrt(max(p, 0.0)) + float(force_change_n)) ** 2
    return upper - d + roundoff(max(abs(p), abs(d)), int(certificate["n_variables"]))

