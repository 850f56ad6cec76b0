"""Metrics against hand-computed cases."""

import numpy as np
import pytest

from shaker_env.metrics import evaluate, magnitude_spectra


def test_hand_computed_case():
    ref = np.array([0.0, 10.0, -10.0, 20.0])
    sim = np.array([0.0, 5.0, -10.0, 0.0])
    m = evaluate(ref, sim, tolerance_n=10.0)
    assert m["rmse_n"] == pytest.approx(np.sqrt((25 + 400) / 4))
    assert m["opr_pct"] == pytest.approx(75.0)  # errors 0, 5, 0, 20
    rms_ref, rms_sim = np.sqrt(600 / 4), np.sqrt(125 / 4)
    assert m["r"] == pytest.approx(abs(rms_ref - rms_sim) / rms_ref)
    assert m["e"] == pytest.approx((0 + 5 + 0 + 20) / 4 / 20)
    assert m["c"] == pytest.approx(np.corrcoef(ref, sim)[0, 1])


def test_perfect_replication():
    ref = np.sin(np.linspace(0, 20, 1000)) * 100
    m = evaluate(ref, ref)
    assert m["rmse_n"] == 0 and m["opr_pct"] == 100 and m["r"] == 0 and m["e"] == 0
    assert m["c"] == pytest.approx(1.0) and m["spectral_error"] == pytest.approx(0.0) and m["accepted"]


def test_spectrum_amplitude_of_a_sine():
    fs = 1000.0
    t = np.arange(20000) / fs
    spec = magnitude_spectra(50 * np.sin(2 * np.pi * 2 * t), np.zeros_like(t), fs)
    k = np.argmax(spec["reference_n"])
    assert spec["freqs_hz"][k] == pytest.approx(2.0) and spec["reference_n"][k] == pytest.approx(50.0, rel=1e-6)


def test_bad_input():
    with pytest.raises(ValueError, match="equal length"):
        evaluate(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        evaluate(np.array([1.0, np.nan]), np.zeros(2))
