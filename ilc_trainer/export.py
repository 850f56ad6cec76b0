"""``python -m ilc_trainer export``: a drive as a file a DAQ or signal generator plays, checked before it is written.

::

    python -m ilc_trainer export RUN_DIR [--play NN] --out FILE [--format csv|npy|wav] [--ramp-s 0.5]

The drive (the run's ``drive.csv``, or a lab play's) gets raised-cosine fade-in and fade-out ramps
within its first and last ``ramp_s`` (the reference's zero padding), so the DAQ starts and stops
without a step. *Then* the file, ramps included, is checked: ``|V| <= v_max`` and the displacement of
the drive and its run-out within the stroke, on the model and on every corner of the robust region
(``robust.mismatch_pct`` and the shaker file's ``uncertainty:``); a lab play is checked on its own prediction
from the measured state (the loop's, which knows the plant better than the region does). A drive that fails is not written:
there is no option to force it. Beside the file goes ``FILE.json``: sampling rate, units, the model and
limits it was checked for, the predicted peaks and the file's SHA-256. ``drive.csv`` itself is not changed.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ilc_trainer.cli_common import run_cli
from ilc_trainer.config import ConfigError, load_config
from shaker_env.io import atomic_write_bytes, atomic_write_json, read_csv
from shaker_env.limits import simulate_with_runout, voltage_limit_v

FORMATS = ("csv", "npy", "wav")


class ExportError(ValueError):
    """The drive cannot be exported (beyond a limit, bad arguments, a file in the way); nothing was written."""


def fade(drive_v: np.ndarray, ramp_samples: int) -> np.ndarray:
    """``drive_v`` multiplied by raised-cosine ramps over its first and last ``ramp_samples``."""
    out = np.asarray(drive_v, dtype=float).copy()
    k = int(ramp_samples)
    if k <= 0:
        return out
    w = 0.5 - 0.5 * np.cos(np.pi * (np.arange(k) + 0.5) / k)
    out[:k] *= w
    out[-k:] *= w[::-1]
    return out


def encode(drive_v: np.ndarray, fs_hz: float, fmt: str, full_scale_v: float) -> bytes:
    """The file's bytes: CSV ``t_s,voltage_v``; ``.npy`` float64 volts; WAV float32 with ``full_scale_v`` = 1.0."""
    if fmt == "csv":
        t = np.arange(drive_v.size) / fs_hz
        buf = io.StringIO()
        buf.write("t_s,voltage_v\n")
        np.savetxt(buf, np.column_stack([t, drive_v]), delimiter=",", fmt="%.9g")
        return buf.getvalue().encode()
    if fmt == "npy":
        buf_b = io.BytesIO()
        np.save(buf_b, np.asarray(drive_v, dtype=np.float64))
        return buf_b.getvalue()
    from scipy.io import wavfile

    if abs(fs_hz - round(fs_hz)) > 1e-9:
        raise ExportError(f"--format wav needs an integer sampling rate, got {fs_hz:g} Hz")
    buf_b = io.BytesIO()
    wavfile.write(buf_b, int(round(fs_hz)), (np.asarray(drive_v) / full_scale_v).astype(np.float32))
    return buf_b.getvalue()


def export(run_dir: str | Path, out: str | Path, *, play: int | None = None, fmt: str | None = None,
           ramp_s: float = 0.5) -> dict[str, Any]:
    """Check and write the export; returns the sidecar document. Raises :class:`ExportError`."""
    run_dir, out = Path(run_dir), Path(out)
    suffix = out.suffix.lstrip(".").lower()
    if fmt is None and suffix and suffix not in FORMATS:  # x.flac must not silently hold a CSV
        raise ExportError(f"--out {out}: unknown extension '.{suffix}': expected .{', .'.join(FORMATS)} "
                          "(or name the format with --format)")
    fmt = fmt or (suffix if suffix in FORMATS else "csv")
    if fmt not in FORMATS:
        raise ExportError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if not (isinstance(ramp_s, (int, float)) and np.isfinite(ramp_s) and ramp_s >= 0):
        raise ExportError(f"--ramp-s: expected a duration >= 0 s, got {ramp_s!r}")
    cfg_path = run_dir / "config.yaml"
    if not cfg_path.is_file():
        raise ExportError(f"{run_dir}: not a run directory (no config.yaml)")
    config = load_config(cfg_path)
    source = run_dir / "drive.csv" if play is None else run_dir / "lab" / f"play{play:02d}" / "drive.csv"
    if not source.is_file():
        raise ExportError(f"{source}: no such drive" + ("" if play is None else f" (is there a play {play}?)"))
    try:
        drive = np.asarray(read_csv(source)["voltage_v"], dtype=float)
    except (ValueError, OSError, KeyError) as exc:
        raise ExportError(f"{source}: not a drive file ({exc})") from None
    model = config.build_model(stroke_mode="ignore")
    fs = model.fs_hz
    ramp = int(round(ramp_s * fs))
    pad = int(config.reference.pad_samples)
    if ramp > max(pad, 0):
        raise ExportError(f"--ramp-s {ramp_s:g}: longer than the reference's zero padding ({pad / fs:g} s): the "
                          "ramps would cut into the force; use a shorter ramp or pad the reference more")
    faded = fade(drive, ramp)
    v_max = voltage_limit_v(model, config.lab.v_max if play is not None else None)
    peak_v = float(np.max(np.abs(faded)))
    if peak_v > v_max * (1 + 1e-12):
        raise ExportError(f"{source}: the drive reaches {peak_v:.4f} V, beyond {v_max:g} V: not exported")
    stroke = model.params.stroke_m
    peaks = {}
    if play is None:  # an offline drive: the model and every corner of the robust region
        checks = {"model": model, **{f"corner{i:02d}": m for i, m in enumerate(config.robust_models(model))}}
        for name, m in checks.items():
            sim, tail = simulate_with_runout(m, faded)
            peaks[name] = max(float(np.max(np.abs(sim.displacement_m))), tail.peak_displacement_m)
    else:  # a lab play: the loop's own check (its model, the plausibility corners, from the measured state)
        from ilc_trainer.lab import check_play_file
        from ilc_trainer.lab_checks import LabError

        try:
            check = check_play_file(run_dir, play, faded)
        except LabError as exc:
            raise ExportError(f"{source}: with the ramps: {exc}: not exported") from None
        checks = {"model": model, **{name: None for name in check.peaks_m if name != "model"}}
        peaks = dict(check.peaks_m)
        stroke = check.stroke_m
    worst = max(peaks, key=peaks.get)
    if peaks[worst] > stroke:
        raise ExportError(f"{source}: with the ramps the displacement reaches {100 * peaks[worst]:.2f} cm on "
                          f"{worst} (stroke +-{100 * stroke:g} cm): not exported")
    data = encode(faded, fs, fmt, model.params.v_limit_v)
    sidecar = Path(str(out) + ".json")
    if out.exists():
        try:
            owned = json.loads(sidecar.read_text()).get("sha256") == hashlib.sha256(out.read_bytes()).hexdigest()
        except (OSError, json.JSONDecodeError, AttributeError):
            owned = False
        if not owned:
            raise ExportError(f"{out}: exists and was not written by export (no matching {sidecar.name}); "
                              "choose another --out")
    doc = {
        "file": out.name, "format": fmt, "fs_hz": fs, "n_samples": int(faded.size),
        "duration_s": faded.size / fs, "units": "V" if fmt != "wav" else f"full scale 1.0 = {model.params.v_limit_v:g} V",
        "wav_full_scale_v": model.params.v_limit_v if fmt == "wav" else None,
        "source": str(source.resolve()), "ramp_s": ramp / fs, "shaker": model.params.to_dict(),
        "robust_region": {"mismatch_pct": config.robust.mismatch_pct, "uncertainty": config.shaker_uncertainty(),
                          "corners_checked": len(checks) - 1},
        "limits": {"v_max_v": v_max, "stroke_m": stroke},
        "predicted_peak_voltage_v": peak_v, "predicted_peak_displacement_m": peaks["model"],
        "robust_peak_displacement_m": peaks[worst],
        "worst_check": worst,
        "sha256": hashlib.sha256(data).hexdigest(),
    }
    atomic_write_bytes(out, data)
    atomic_write_json(sidecar, doc)
    return doc


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m ilc_trainer export``."""
    parser = argparse.ArgumentParser(prog="python -m ilc_trainer export", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--play", type=int, default=None, metavar="NN", help="a lab play's drive instead of the run's")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--format", choices=FORMATS, default=None, help="default: from --out's suffix, else csv")
    parser.add_argument("--ramp-s", type=float, default=0.5, help="fade-in/fade-out ramps, s (within the padding)")
    args = parser.parse_args(argv)

    def _main() -> int:
        try:
            doc = export(args.run_dir, args.out, play=args.play, fmt=args.format, ramp_s=args.ramp_s)
        except ExportError as exc:
            raise ConfigError(str(exc)) from None
        print(f"wrote {args.out} ({doc['format']}, {doc['n_samples']} samples at {doc['fs_hz']:g} Hz, peak "
              f"{doc['predicted_peak_voltage_v']:.3f} V, displacement {100 * doc['predicted_peak_displacement_m']:.2f} cm "
              f"on the model, {100 * doc['robust_peak_displacement_m']:.2f} cm worst ({doc['worst_check']})) "
              f"and {args.out}.json")
        return 0

    return run_cli(_main)


if __name__ == "__main__":
    sys.exit(main())
