"""The observation layout shared by the env, the vector env and the trainer's network inputs.

An observation at instant ``i`` is three windows of ``m`` samples, each taken with stride ``d``::

    [ F_ref[i], F_ref[i+d], ..., F_ref[i+m-d]          (future reference, / force_scale_n)
      V[i-m+d-1], ..., V[i-1]                          (past drive,       / v_max)
      F[i-m+d-1], ..., F[i-1] ]                        (past force,       / force_scale_n)

so its length is ``3 m / d``. Samples before the start are zeros (the episode starts at rest) and
reference samples beyond the end are zeros (the reference is padded).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Default force scale, N: the shaker's approximate force capacity, so scaled forces are of order one.
FORCE_SCALE_N = 400.0


@dataclass(frozen=True)
class ObservationSpec:
    """Window length ``m``, stride ``decimation`` and the scales that bring values to order one."""

    m: int = 500
    decimation: int = 1
    force_scale_n: float = FORCE_SCALE_N
    v_max: float = 3.7

    def __post_init__(self) -> None:
        if self.m < 1:
            raise ValueError(f"m: expected >= 1, got {self.m}")
        if self.decimation < 1 or self.m % self.decimation:
            raise ValueError(f"decimation: expected a divisor of m={self.m}, got {self.decimation}")
        if self.force_scale_n <= 0 or self.v_max <= 0:
            raise ValueError("force_scale_n and v_max must be > 0")

    @property
    def window(self) -> int:
        """Entries per window (``m / decimation``)."""
        return self.m // self.decimation

    @property
    def size(self) -> int:
        """Observation length (``3 m / decimation``)."""
        return 3 * self.window

    def future_offsets(self) -> np.ndarray:
        """Offsets from ``i`` of the reference samples in the observation."""
        return np.arange(0, self.m, self.decimation)

    def past_offsets(self) -> np.ndarray:
        """Offsets from ``i`` (negative) of the past drive/force samples in the observation."""
        return np.arange(-self.m + self.decimation - 1, 0, self.decimation)

    def build(self, reference_n: np.ndarray, drive_v: np.ndarray, force_n: np.ndarray,
              indices: np.ndarray) -> np.ndarray:
        """Observations at ``indices`` of whole signals, vectorised: shape ``(len(indices), size)``, float32.

        Args:
            reference_n: the (padded) reference, N, shape ``(n,)``.
            drive_v: the drive applied so far, V, shape ``(n,)``.
            force_n: the force produced, N, shape ``(n,)`` (``force_n[i]`` answers ``drive_v[i]``).
            indices: instants ``i`` at which the observation is wanted (before ``drive_v[i]`` is chosen).
        """
        n = reference_n.shape[-1]
        idx = np.asarray(indices)[:, None]
        fut = idx + self.future_offsets()[None, :]
        past = idx + self.past_offsets()[None, :]
        ref = np.concatenate([np.asarray(reference_n, float), np.zeros(self.m)])
        vol = np.concatenate([np.zeros(self.m), np.asarray(drive_v, float)])
        frc = np.concatenate([np.zeros(self.m), np.asarray(force_n, float)])
        if drive_v.shape[-1] != n or force_n.shape[-1] != n:
            raise ValueError("reference_n, drive_v and force_n must have equal lengths")
        out = np.empty((idx.shape[0], self.size), dtype=np.float32)
        w = self.window
        out[:, :w] = ref[fut] / self.force_scale_n
        out[:, w:2 * w] = vol[past + self.m] / self.v_max
        out[:, 2 * w:] = frc[past + self.m] / self.force_scale_n
        return out
