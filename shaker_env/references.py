"""Ground-reaction-force references: recordings, their preparation, and synthetic generators.

A :class:`Recording` is what a file holds (per-foot forces at the insoles' rate); a
:class:`Reference` is what every method replicates (the summed, zero-mean, resampled and padded
force at the shaker's rate).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal


@dataclass
class Recording:
    """Forces as recorded by insoles (or read from a CSV).

    Attributes:
        t_s: sample times, s (monotonic, starting where the file starts).
        left_n: left-foot total force, N (for a single-channel file: the total force).
        right_n: right-foot total force, N (zeros for a single-channel file).
        fs_hz: sampling rate derived from the time column, Hz.
        n_dropouts: number of lost samples detected and interpolated.
        meta: everything else the file said (name, comment, channel names, zones, IMU, source path).
    """

    t_s: np.ndarray
    left_n: np.ndarray
    right_n: np.ndarray
    fs_hz: float
    n_dropouts: int = 0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def total_n(self) -> np.ndarray:
        """Sum of both feet, N."""
        return self.left_n + self.right_n


@dataclass
class Reference:
    """The force every method replicates.

    Attributes:
        force_n: zero-mean force at ``fs_hz`` with ``pad_samples`` zeros at both ends, N.
        fs_hz: sampling rate, Hz.
        pad_samples: zeros added at the start and at the end (Section 4.2).
        removed_offset_n: the static offset (mean) removed from the recording, N.
        meta: provenance (file or synthetic kind, seed and parameters).
    """

    force_n: np.ndarray
    fs_hz: float = 1000.0
    pad_samples: int = 0
    removed_offset_n: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def t_s(self) -> np.ndarray:
        """Sample times, s, starting at 0."""
        return np.arange(self.force_n.size) / self.fs_hz

    @property
    def duration_s(self) -> float:
        """Length including the padding, s."""
        return self.force_n.size / self.fs_hz


def pad(force_n: np.ndarray, pad_samples: int) -> np.ndarray:
    """``force_n`` with ``pad_samples`` zeros at both ends."""
    if pad_samples < 0:
        raise ValueError(f"pad_samples: expected >= 0, got {pad_samples}")
    return np.pad(np.asarray(force_n, dtype=float), (pad_samples, pad_samples))


def prepare(recording: Recording, fs_hz: float = 1000.0, pad_samples: int = 500) -> Reference:
    """Sum the feet, remove the static offset (mean), resample to ``fs_hz`` and pad (Section 2, 4.2).

    Resampling is polyphase with scipy's anti-aliasing FIR (``scipy.signal.resample_poly``).
    """
    total = np.asarray(recording.total_n, dtype=float)
    if total.size < 2:
        raise ValueError("prepare: the recording has fewer than 2 samples")
    if not np.all(np.isfinite(total)):
        raise ValueError("prepare: the recording contains NaN or infinite forces")
    offset = float(np.mean(total))
    centred = total - offset
    from fractions import Fraction

    ratio = Fraction(float(fs_hz) / float(recording.fs_hz)).limit_denominator(1000)
    resampled = signal.resample_poly(centred, ratio.numerator, ratio.denominator, padtype="line")
    meta = dict(recording.meta)
    meta.update(source_fs_hz=float(recording.fs_hz), n_dropouts=int(recording.n_dropouts))
    return Reference(pad(resampled, pad_samples), float(fs_hz), int(pad_samples), offset, meta)
