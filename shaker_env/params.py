"""Physical parameters of an inertial electrodynamic shaker (voltage-mode APS 400 by default).

The field names double as YAML keys (``shaker:`` sections of every config and the files written by
``python -m shaker_env.identify``), so they are a public contract: do not rename them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

#: fields that may be zero (every other field must be > 0)
NON_NEGATIVE_FIELDS: tuple[str, ...] = ("latency_s",)
#: the largest dead time a DAQ plausibly has, s (identify fits up to this)
MAX_LATENCY_S = 0.05
#: the APS 400 amplifier's input range, V: the hard bound on every drive unless ``amplifier_max_v`` is raised
APS400_AMPLIFIER_MAX_V = 5.0
#: the key of the 1-sigma uncertainties ``identify`` writes beside the parameters (read by :func:`read_uncertainty`)
UNCERTAINTY_KEY = "uncertainty"


@dataclass(frozen=True)
class ShakerParams:
    """Parameters of Eq. (1), G_A(s) = K_A s^2 / (s^2 + 2 xi_A omega_A s + omega_A^2) * 1 / (s + epsilon).

    Defaults are the paper's identified APS 400 values (Section 3) and the device's limits.

    Attributes:
        k_a_n_per_v: transducer constant K_A in N/V (voltage mode, amplifier gain included).
        omega_a_rad_s: suspension natural frequency omega_A in rad/s.
        xi_a: suspension damping ratio xi_A (dimensionless, > 0).
        epsilon_rad_s: low-pass pole epsilon in rad/s.
        moving_mass_kg: reaction (moving) mass in kg; force = moving mass x acceleration.
        stroke_m: half stroke in m; the moving mass must stay within +-stroke_m.
        v_limit_v: amplifier input limit in V; drives are saturated at +-v_limit_v (at most ``amplifier_max_v``).
        latency_s: the DAQ's output-to-input dead time beyond the one sample of a simultaneously sampling
            DAQ, s (>= 0, fractional samples allowed): the drive reaches the shaker this much later than the
            model's sample convention says. ``identify`` fits it (its delay minus one sample).
        amplifier_max_v: the amplifier input's hard bound, V (the APS 400's 5 V). No voltage setting
            (``v_limit_v``, any method's ``v_max``) may exceed it; raising it is one deliberate key that
            every run then warns about (:func:`amplifier_warning`), never a typo away.
    """

    k_a_n_per_v: float = 4113.0
    omega_a_rad_s: float = 15.02
    xi_a: float = 0.23
    epsilon_rad_s: float = 62.08
    moving_mass_kg: float = 31.2
    stroke_m: float = 0.08
    v_limit_v: float = 5.0
    latency_s: float = 0.0
    amplifier_max_v: float = APS400_AMPLIFIER_MAX_V

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"ShakerParams.{f.name}: expected a number, got {value!r}")
            if f.name in NON_NEGATIVE_FIELDS:
                if not math.isfinite(value) or value < 0:
                    raise ValueError(f"ShakerParams.{f.name}: expected a finite value >= 0, got {value!r}")
            elif not math.isfinite(value) or value <= 0:
                raise ValueError(f"ShakerParams.{f.name}: expected a finite value > 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        if self.latency_s > MAX_LATENCY_S:
            raise ValueError(f"ShakerParams.latency_s: expected at most {MAX_LATENCY_S:g} s (a DAQ's dead time), "
                             f"got {self.latency_s!r}")
        if self.v_limit_v > self.amplifier_max_v:
            raise ValueError(f"ShakerParams.v_limit_v: {self.v_limit_v:g} V is beyond the amplifier input's hard bound "
                             f"amplifier_max_v = {self.amplifier_max_v:g} V; raise amplifier_max_v deliberately "
                             "only if your amplifier takes more")

    def amplifier_warning(self) -> str | None:
        """The line every run prints when ``amplifier_max_v`` was raised above the APS 400's 5 V (else ``None``)."""
        if self.amplifier_max_v <= APS400_AMPLIFIER_MAX_V:
            return None
        return (f"shaker.amplifier_max_v = {self.amplifier_max_v:g} V is above the APS 400 amplifier's "
                f"{APS400_AMPLIFIER_MAX_V:g} V input: drives up to {self.v_limit_v:g} V will be handed out; make sure "
                "your amplifier takes them")

    # -- derived quantities -------------------------------------------------------------------
    @property
    def suspension_stiffness_n_per_m(self) -> float:
        """Suspension stiffness k = m omega^2 in N/m."""
        return self.moving_mass_kg * self.omega_a_rad_s**2

    @property
    def suspension_damping_n_s_per_m(self) -> float:
        """Suspension viscous damping c = 2 xi omega m in N s/m."""
        return 2.0 * self.xi_a * self.omega_a_rad_s * self.moving_mass_kg

    def transfer_function(self, s: complex | Any) -> Any:
        """Analytic G_A(s) in N/V of Eq. (1), for a scalar or array of complex frequencies s."""
        w, xi, eps = self.omega_a_rad_s, self.xi_a, self.epsilon_rad_s
        return self.k_a_n_per_v * s**2 / (s**2 + 2 * xi * w * s + w**2) / (s + eps)

    # -- (de)serialisation ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, float]:
        """The parameters as a plain ``{field: value}`` dict (YAML/JSON friendly)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "ShakerParams") -> ShakerParams:
        """Build from a mapping; unknown keys raise ``ValueError`` naming ``source`` and the key."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a mapping of ShakerParams fields, got {type(data).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        data = {k: v for k, v in data.items() if k != UNCERTAINTY_KEY}  # read by read_uncertainty, not here
        unknown = [k for k in data if k not in names]
        if unknown:
            import difflib

            hints = []
            for k in unknown:
                close = difflib.get_close_matches(str(k), names, n=1)
                hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            raise ValueError(f"{source}: unknown shaker parameter(s) {', '.join(hints)}; valid: {names}")
        try:
            return cls(**data)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> ShakerParams:
        """Read a YAML file of ``ShakerParams`` fields (missing fields keep their defaults)."""
        from shaker_env.io import load_yaml

        path = Path(path)
        try:
            data = load_yaml(path.read_text(), str(path))  # YAML 1.2 numbers (1e12), no alias bombs
        except FileNotFoundError:
            raise FileNotFoundError(f"{path}: shaker parameter file not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: cannot read the shaker parameter file ({exc})") from None
        return cls.from_dict(data or {}, source=str(path))

    def to_yaml(self, path: str | Path, uncertainty: dict[str, float] | None = None) -> None:
        """Write the parameters as YAML, atomically, with an optional ``uncertainty:`` block (1 sigma each)."""
        from shaker_env.io import atomic_write_text

        data: dict[str, Any] = self.to_dict()
        if uncertainty:
            data[UNCERTAINTY_KEY] = {k: float(v) for k, v in uncertainty.items()}
        atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))


def read_uncertainty(data: dict[str, Any] | str | Path | None, source: str = "shaker") -> dict[str, float]:
    """The ``uncertainty:`` block (1-sigma per parameter, same units) of a shaker mapping or YAML file.

    Returns ``{}`` when there is none. Unknown parameter names or negative values raise ``ValueError``.
    """
    if data is None:
        return {}
    if isinstance(data, (str, Path)):
        path = Path(data)
        from shaker_env.io import load_yaml

        try:
            data = load_yaml(path.read_text(), str(path)) or {}  # YAML 1.2 numbers, no alias bombs
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: cannot read the shaker file ({exc})") from None
        source = str(path)
    if not isinstance(data, dict):
        return {}
    block = data.get(UNCERTAINTY_KEY)
    if block is None:
        return {}
    if not isinstance(block, dict):
        raise ValueError(f"{source}: {UNCERTAINTY_KEY}: expected a mapping of parameter: 1-sigma value")
    names = [f.name for f in dataclasses.fields(ShakerParams)]
    out: dict[str, float] = {}
    for key, value in block.items():
        if key not in names:
            raise ValueError(f"{source}: {UNCERTAINTY_KEY}.{key}: not a shaker parameter (valid: {names})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{source}: {UNCERTAINTY_KEY}.{key}: expected a finite 1-sigma value >= 0, got {value!r}")
        out[key] = float(value)
    return out
