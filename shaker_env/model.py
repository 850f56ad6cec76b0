"""The discretised shaker: Eq. (1) as a 3-state model, with the amplifier and stroke limits.

This is the only discretisation in the code base: the env, the vector env, the trainer's batched
rollouts, system identification and every baseline call this module.

State convention
----------------
The state is ``[x, v, a]``: moving-mass displacement (m), velocity (m/s) and acceleration (m/s^2)
of the linear suspension (``a`` excludes end-stop contact forces). In continuous time::

    x' = v,   v' = a (+ f_e / m),
    a' = -eps w^2 x - (w^2 + 2 xi w eps) v - (eps + 2 xi w) a + (K_A / m) V  (- c_s/m^2 f_e)

which is G_A(s) of Eq. (1) from V to the inertial force m a. It is ZOH-discretised at ``fs_hz``.

Sample convention: sample ``i`` of every output is taken at the *end* of the interval in which the
drive sample ``V[i]`` is held, so ``force_n[i]`` depends on ``V[0..i]`` (a DAQ writes V[i], then reads
the response one sample later). ``force_n[i]`` is what is compared with the reference sample ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import signal

from shaker_env.params import ShakerParams

StrokeMode = Literal["terminate", "endstop", "ignore"]
STROKE_MODES: tuple[str, ...] = ("terminate", "endstop", "ignore")
OUTPUTS: tuple[str, ...] = ("force", "displacement", "velocity")
#: penetration over which the end-stop damping builds up, m
ENDSTOP_ENGAGE_M = 1e-3


@dataclass
class SimResult:
    """Response of the shaker to a drive; arrays have the drive's shape ``(n,)`` or ``(batch, n)``.

    Attributes:
        force_n: inertial force on the structure (moving mass x total acceleration), N.
        displacement_m: moving-mass displacement relative to the frame, m.
        velocity_m_s: moving-mass velocity, m/s.
        voltage_v: the drive actually applied (after amplifier saturation), V.
        stroke_violated: True where ``|displacement| > stroke`` occurred (bool, or array per signal).
        first_violation: index of the first stroke violation, -1 if none (int, or array per signal).
        final_state: state ``[x, v, a]`` after the last sample, shape ``(3,)`` or ``(batch, 3)``.
    """

    force_n: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    voltage_v: np.ndarray
    stroke_violated: np.ndarray | bool
    first_violation: np.ndarray | int
    final_state: np.ndarray


class ShakerModel:
    """The APS 400 (or any ``ShakerParams``) as a discrete 3-state model with its limits.

    Args:
        params: physical parameters (defaults: the paper's APS 400).
        fs_hz: sampling rate of the drive and of all outputs, Hz.
        stroke_mode: ``"terminate"`` flags a stroke violation (``SimResult.stroke_violated``; the env
            ends the episode), ``"endstop"`` adds a stiff, damped end-stop contact beyond +-stroke whose
            impact force appears in the output (the truly nonlinear plant), ``"ignore"`` does neither.
        endstop_stiffness_n_per_m: end-stop contact stiffness (``"endstop"`` mode).
        endstop_damping_ratio: end-stop contact damping ratio relative to the moving mass.
    """

    def __init__(
        self,
        params: ShakerParams | None = None,
        fs_hz: float = 1000.0,
        stroke_mode: StrokeMode = "terminate",
        endstop_stiffness_n_per_m: float = 5.0e5,
        endstop_damping_ratio: float = 0.3,
    ) -> None:
        if stroke_mode not in STROKE_MODES:
            raise ValueError(f"stroke_mode: expected one of {STROKE_MODES}, got {stroke_mode!r}")
        if not np.isfinite(fs_hz) or fs_hz <= 0:
            raise ValueError(f"fs_hz: expected a positive sampling rate, got {fs_hz!r}")
        if endstop_stiffness_n_per_m <= 0 or endstop_damping_ratio < 0:
            raise ValueError("endstop_stiffness_n_per_m must be > 0 and endstop_damping_ratio >= 0")
        self.params = params if params is not None else ShakerParams()
        self.fs_hz = float(fs_hz)
        self.dt_s = 1.0 / self.fs_hz
        self.stroke_mode: StrokeMode = stroke_mode
        self.endstop_stiffness_n_per_m = float(endstop_stiffness_n_per_m)
        self.endstop_damping_n_s_per_m = float(
            2.0 * endstop_damping_ratio * np.sqrt(endstop_stiffness_n_per_m * self.params.moving_mass_kg)
        )

        p = self.params
        w, xi, eps, m = p.omega_a_rad_s, p.xi_a, p.epsilon_rad_s, p.moving_mass_kg
        c_s = p.suspension_damping_n_s_per_m
        a_c = np.array(
            [
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
                [-eps * w**2, -(w**2 + 2 * xi * w * eps), -(eps + 2 * xi * w)],
            ]
        )
        # Second input: an end-stop force on the mass. It enters v' directly and, through the
        # suspension damper's reaction, the derivative of the linear acceleration state.
        b_c = np.array([[0.0, 0.0], [0.0, 1.0 / m], [p.k_a_n_per_v / m, -c_s / m**2]])
        ad, bd, *_ = signal.cont2discrete((a_c, b_c, np.eye(3), np.zeros((3, 2))), self.dt_s, method="zoh")
        self.a_c, self.b_c = a_c, b_c
        #: discrete state matrix (3, 3) and input matrix (3, 2) for inputs [V, f_endstop]
        self.ad: np.ndarray = np.ascontiguousarray(ad)
        self.bd: np.ndarray = np.ascontiguousarray(bd)
        self._tf_cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def linear_twin(self) -> ShakerModel:
        """This model when it is linear, else the same plant with ``stroke_mode="ignore"``.

        Inside the stroke the end-stop plant is exactly linear, so checks and iterations on drives that
        stay inside it can use the fast whole-signal filter path.
        """
        if self.stroke_mode != "endstop":
            return self
        return ShakerModel(self.params, fs_hz=self.fs_hz, stroke_mode="ignore")

    # -- linear building blocks ----------------------------------------------------------------
    def _output_row(self, output: str) -> np.ndarray:
        rows = {"displacement": [1.0, 0.0, 0.0], "velocity": [0.0, 1.0, 0.0],
                "force": [0.0, 0.0, self.params.moving_mass_kg]}
        if output not in rows:
            raise ValueError(f"output: expected one of {OUTPUTS}, got {output!r}")
        return np.array(rows[output])

    def transfer_function(self, output: str = "force") -> tuple[np.ndarray, np.ndarray]:
        """Discrete transfer function ``(b, a)`` from voltage to ``output`` for ``scipy.signal.lfilter``.

        ``output`` is ``"force"`` (N/V), ``"displacement"`` (m/V) or ``"velocity"`` (m/s/V); it follows
        the module's sample convention (``y[i]`` depends on ``V[0..i]``) and ignores saturation.
        """
        if output not in self._tf_cache:
            c = self._output_row(output)[None, :]
            b, a = signal.ss2tf(self.ad, self.bd[:, :1], c @ self.ad, c @ self.bd[:, :1])
            self._tf_cache[output] = (np.ravel(b), np.ravel(a))
        return self._tf_cache[output]

    def impulse_response(self, n_samples: int, output: str = "force") -> np.ndarray:
        """The first ``n_samples`` of the linear response to a unit drive sample at index 0."""
        u = np.zeros(n_samples)
        u[0] = 1.0
        b, a = self.transfer_function(output)
        return signal.lfilter(b, a, u)

    def frequency_response(self, freqs_hz: np.ndarray | float, discrete: bool = True) -> np.ndarray:
        """Complex force FRF in N/V at ``freqs_hz``.

        With ``discrete=True`` (default) this is the ZOH model actually simulated (including the
        sample convention); ``discrete=False`` evaluates the analytic G_A(j 2 pi f) of Eq. (1).
        """
        f = np.asarray(freqs_hz, dtype=float)
        if not discrete:
            return self.params.transfer_function(2j * np.pi * f)
        b, a = self.transfer_function("force")
        _, h = signal.freqz(b, a, worN=2 * np.pi * np.atleast_1d(f) / self.fs_hz)
        return h.reshape(f.shape)

    # -- stepping --------------------------------------------------------------------------------
    def endstop_force(self, displacement_m: np.ndarray, velocity_m_s: np.ndarray) -> np.ndarray:
        """Contact force on the mass (N) from the end stops, zero inside +-stroke (push only)."""
        s = self.params.stroke_m
        over = np.abs(displacement_m) - s
        # The damping grows over the first millimetre of penetration (as in Hunt-Crossley contact), so a
        # mass that merely touches the stop feels no jump in force.
        engage = np.clip(over / ENDSTOP_ENGAGE_M, 0.0, 1.0)
        f = -np.sign(displacement_m) * (self.endstop_stiffness_n_per_m * over) - engage * self.endstop_damping_n_s_per_m * velocity_m_s
        # A contact can only push the mass back, never pull it into the stop.
        f = np.where(np.sign(f) == -np.sign(displacement_m), f, 0.0)
        return np.where(over > 0, f, 0.0)

    def step(self, state: np.ndarray, voltage: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance by one sample, batched over any leading axes.

        Args:
            state: ``(..., 3)`` states ``[x, v, a]``.
            voltage: drive held over this sample, shape ``(...)``; saturated at +-``v_limit_v``.

        Returns:
            ``(new_state, force_n, displacement_m)`` at the end of the sample.
        """
        state = np.asarray(state, dtype=float)
        # np.minimum/maximum rather than np.clip: the latter's wrapper costs ~4 µs, a tenth of a vector-env step
        v = np.minimum(np.maximum(voltage, -self.params.v_limit_v), self.params.v_limit_v)
        if self.stroke_mode == "endstop":
            fe = self.endstop_force(state[..., 0], state[..., 1])
            new = state @ self.ad.T + np.multiply.outer(v, self.bd[:, 0]) + np.multiply.outer(fe, self.bd[:, 1])
            force = self.params.moving_mass_kg * new[..., 2] + self.endstop_force(new[..., 0], new[..., 1])
        else:
            new = state @ self.ad.T + np.multiply.outer(v, self.bd[:, 0])
            force = self.params.moving_mass_kg * new[..., 2]
        return new, force, new[..., 0]

    # -- whole signals ---------------------------------------------------------------------------
    def simulate(self, voltage: np.ndarray, initial_state: np.ndarray | None = None) -> SimResult:
        """Simulate a drive ``(n,)`` or a batch ``(batch, n)``; vectorised over the batch.

        The linear modes (``"terminate"``, ``"ignore"``) filter whole signals at once; ``"endstop"`` is
        nonlinear and steps sample by sample (vectorised over the batch).
        """
        volts = np.asarray(voltage, dtype=float)
        if volts.ndim not in (1, 2):
            raise ValueError(f"voltage: expected shape (n,) or (batch, n), got {volts.shape}")
        if volts.shape[-1] == 0:
            raise ValueError("voltage: empty drive signal")
        if not np.all(np.isfinite(volts)):
            raise ValueError("voltage: drive contains NaN or infinite samples")
        single = volts.ndim == 1
        v2 = np.clip(np.atleast_2d(volts), -self.params.v_limit_v, self.params.v_limit_v)
        batch, n = v2.shape
        x0 = np.zeros((batch, 3)) if initial_state is None else np.broadcast_to(
            np.asarray(initial_state, dtype=float), (batch, 3)).copy()

        if self.stroke_mode == "endstop":
            states = np.empty((batch, n, 3))
            force = np.empty((batch, n))
            s = x0
            for i in range(n):
                s, force[:, i], _ = self.step(s, v2[:, i])
                states[:, i] = s
            disp, vel = states[..., 0], states[..., 1]
            final = s
        else:
            outs = {}
            for name in OUTPUTS:
                b, a = self.transfer_function(name)
                outs[name] = signal.lfilter(b, a, v2, axis=-1)
            if initial_state is not None and np.any(x0):
                free = self._free_response(x0, n)  # (batch, n, 3) states at samples 1..n
                outs["displacement"] = outs["displacement"] + free[..., 0]
                outs["velocity"] = outs["velocity"] + free[..., 1]
                outs["force"] = outs["force"] + self.params.moving_mass_kg * free[..., 2]
            force, disp, vel = outs["force"], outs["displacement"], outs["velocity"]
            final = np.stack([disp[:, -1], vel[:, -1], force[:, -1] / self.params.moving_mass_kg], axis=-1)

        over = np.abs(disp) > self.params.stroke_m
        violated = over.any(axis=-1)
        first = np.where(violated, over.argmax(axis=-1), -1)
        if single:
            return SimResult(force[0], disp[0], vel[0], v2[0], bool(violated[0]), int(first[0]), final[0])
        return SimResult(force, disp, vel, v2, violated, first, final)

    def _free_response(self, x0: np.ndarray, n: int) -> np.ndarray:
        """States ``A^k x0`` for k = 1..n via the eigen-decomposition (no loop over samples)."""
        lam, w = np.linalg.eig(self.ad)
        coef = np.linalg.solve(w, x0.T.astype(complex))  # (3, batch)
        powers = lam[None, :] ** np.arange(1, n + 1)[:, None]  # (n, 3)
        states = np.einsum("ij,kj,jb->bki", w, powers, coef)
        return states.real
