"""``ShakerForce-v0`` (and the ``-v1`` family): drive an inertial shaker so that its force follows a ground-reaction force.

The registered variants (the paper's setting, an RL-friendly control rate, single-kind short tasks,
each with a train/test split and a normalised score) are tabled in :mod:`shaker_env.variants`; they
are this class with options. This docstring describes the options themselves.

## Description

An inertial electrodynamic shaker (an APS 400 by default: 31.2 kg moving mass, +-8 cm stroke, +-5 V
drive) pushes on a structure with the inertial force of its moving mass. The agent chooses the drive
voltage sample by sample so that this force replicates a reference force (a human ground-reaction
force with its static offset removed, or a synthetic one). The plant is
:class:`shaker_env.model.ShakerModel`, the 3-state ZOH discretisation of Eq. (1) of the paper,
sampled at ``fs_hz`` (1 kHz); one step is one sample. An episode replicates one whole reference.

The environment is assembled from four swappable parts, shared with the batched
:class:`shaker_env.vector_env.ShakerForceVectorEnv` through :class:`ShakerTask`:

- the physical system: a :class:`ShakerModel`, passed in or built from ``params`` + ``stroke_mode``;
- the reference source: one fixed reference, or a seeded sampler drawing a new one per reset
  (by default :class:`SyntheticReferences`, i.e. ``shaker_env.references.synthetic(kind, seed=...)``);
- the reward: :class:`SquaredErrorReward` or any object with the same two methods;
- the stroke (constraint) handling: ``stroke_mode`` ``"terminate"``, ``"endstop"`` or ``"ignore"``.

## Action Space

The action is a ``ndarray`` with shape ``(1,)``, float32, in ``[-1, 1]``: the drive voltage as a
fraction of ``v_max`` (default 3.7 V, the paper's maximum voltage; the RL variants use the project's
5 V). Actions outside ``[-1, 1]`` are clipped, and the voltage is also clipped to the amplifier limit
``v_limit_v`` of the shaker. With ``action_hold = h`` the drive is held for ``h`` samples (one step is
``h`` samples). An action with more than one element is an ``EnvOptionError`` naming the shape (the
native vector env wants ``(num_envs, 1)`` or ``(num_envs,)``), in every vectorisation mode.

| Num | Action                 | Min  | Max |
|-----|------------------------|------|-----|
| 0   | drive voltage / v_max  | -1.0 | 1.0 |

## Observation Space

The observation at sample ``i`` (before ``V[i]`` is chosen) is a float32 ``ndarray`` of shape
``(3 m / d,)`` laid out by :class:`shaker_env.observation.ObservationSpec` (``m`` = 500 samples,
i.e. 0.5 s, and stride ``d`` = ``decimation``, 1 by default); with ``w = m / d``:

| Num          | Observation                                      | Min        | Max       |
|--------------|--------------------------------------------------|------------|-----------|
| 0 .. w-1     | future reference ``F_ref[i + k d] / force_scale_n`` | -obs_bound | obs_bound |
| w .. 2w-1    | past drive ``V[i - m + d - 1 + k d] / v_max``       | -obs_bound | obs_bound |
| 2w .. 3w-1   | past force ``F[i - m + d - 1 + k d] / force_scale_n`` | -obs_bound | obs_bound |

``F_ref`` is the compared reference (reference + ``offset_n``), ``force_scale_n`` = 400 N and
``obs_bound`` = 10 by default. Samples before the start are zeros (the shaker starts at rest),
reference samples past the end are zeros. Values are clipped to ``[-obs_bound, obs_bound]``;
within it the observation equals ``ObservationSpec.build(reference, drive, force, [i])`` exactly,
which is also how the trainer builds its network inputs.

## Rewards

The reward of step ``i`` is the negative squared normalised force error

*r_i = -((F[i] - F_ref[i]) / force_scale_n)<sup>2</sup>*

so it is 0 for a perfect sample and -1 for a 400 N miss. With ``stroke_mode="terminate"``, the step
in which the moving mass leaves +-``stroke_m`` additionally earns the stroke penalty

*-stroke_penalty x (n - i)*

where ``n - i`` counts this and every remaining sample of the reference: with the default
``stroke_penalty = 1`` a crash costs as much as missing by ``force_scale_n`` for the rest of the
episode, so ending an episode early never pays. This is ``reward="squared"`` (the default, the paper's
setting). ``reward="relative"`` (the RL variants, :class:`RelativeErrorReward`) is the improvement over
zero drive relative to the episode's reference power,

*r_i = (F_ref[i]<sup>2</sup> - (F[i] - F_ref[i])<sup>2</sup>) / max(mean(F_ref<sup>2</sup>), 1 N<sup>2</sup>)*

(1 a perfect sample, 0 zero drive, comparable across kinds whose squared-error returns differ 40 x);
its stroke penalty is ``-stroke_penalty x`` the remaining *steps*. With ``action_hold > 1`` (or the
relative reward) a step's reward is the mean of the per-sample terms over its held samples, and the
penalty counts remaining steps.

## Starting State

The shaker starts at rest (zero state, zero drive and force history). Each reset draws the
episode's reference from the reference source with the env's ``np_random`` (seeded by
``reset(seed=...)``) unless ``options["reference"]`` gives one.

## Episode End

- Termination (``terminated=True``): only with ``stroke_mode="terminate"``, when
  ``|displacement| > stroke_m`` (the paper's end-of-stroke collision).
- Truncation (``truncated=True``): after the last sample of the reference (the reference is
  padded with ``m`` zeros at both ends). The end of the reference is never a termination.
- With ``stroke_mode="endstop"`` (a stiff, damped end-stop contact whose impact force appears in
  the output) or ``"ignore"`` the episode never terminates; ``info["stroke_violated"]`` still says
  whether the stroke was exceeded.

Stepping a finished episode raises ``RuntimeError``: call ``reset()``. With a hold, the whole held
step is simulated even when the stroke is left within it; the episode terminates at its end.
``max_episode_steps`` (``gymnasium.make``/``make_vec``, every vectorisation mode, the native vector
env included) truncates as ``TimeLimit`` does; each ``-v1`` spec's value is its episode length.

## Information

``step`` returns ``info`` with Python scalars: ``force_n`` (F[i], N), ``reference_n`` (F_ref[i], N),
``voltage_v`` (V[i] as applied, V), ``displacement_m`` (moving-mass position after the sample, m),
``error_n`` (F[i] - F_ref[i], N), ``within_tolerance`` (``|error_n| < tolerance_n``, 10 N by
default) and ``stroke_violated``. ``reset`` returns ``offset_n`` and ``n_samples`` (the episode
length). :meth:`ShakerForceEnv.episode_signals` returns the whole episode so far as arrays. With
``score=True`` the step that ends an episode (its reference's end, or a crash) adds ``rmse_n``,
``rmse_zero_n``, ``rmse_optimum_n`` and ``score`` (:mod:`shaker_env.score`: 0 zero drive, 1 the
constrained optimum under this env's v_max, fixed offset and hold).

## Rendering

``render_mode="rgb_array"``: ``render()`` returns a 240 x 480 RGB frame of the last 1.5 s and the next
0.5 s (reference, force; displacement within the stroke), drawn with numpy in a few milliseconds (no
figure per frame), so ``gymnasium.wrappers.RecordVideo`` (needs the ``[video]`` extra) of a short episode takes seconds.
``"human"`` shows the same frame in a matplotlib window. The env pickles (plain ``pickle``).

## Arguments

```python
>>> import gymnasium as gym, numpy as np
>>> import shaker_env
>>> gym.register_envs(shaker_env)
>>> force_n = 100 * np.sin(2 * np.pi * 2 * np.arange(2000) / 1000)
>>> env = gym.make("ShakerForce-v0", reference=force_n, stroke_mode="terminate")
>>> env
<OrderEnforcing<PassiveEnvChecker<ShakerForceEnv<ShakerForce-v0>>>>
>>> obs, info = env.reset(seed=0, options={"offset_n": 5.0})
>>> obs.shape, info["n_samples"]
((1500,), 3000)

```

- ``reference``: the reference source. ``None`` (default): a :class:`SyntheticReferences` sampler
  over all synthetic kinds; a kind name or a sequence of kind names: that sampler restricted to them;
  a :class:`shaker_env.references.Reference` (used as given; its ``fs_hz`` must be the model's);
  a 1-D array of forces in N at ``fs_hz`` (padded with ``m`` zeros at both ends, as by
  ``shaker_env.references.prepare``); or a callable ``source(rng, fs_hz, pad_samples)`` returning
  either of the last two.
- ``model``: a :class:`ShakerModel`; or build one from ``params`` (:class:`ShakerParams` or a dict of
  its fields), ``stroke_mode`` (``"terminate"``, ``"endstop"``, ``"ignore"``) and ``fs_hz``.
- ``plant``: a simulated plant around ``params`` (a :class:`shaker_env.plant.PlantSpec` mapping, e.g.
  ``{"mismatch_pct": 10, "seed": 3, "latency_s": 0.003, "base": {...}}``): the episode steps the plant's
  dynamics instead of the model's (the sim-to-real gap; sensor noise is not added to observations).
- ``m``, ``decimation``, ``force_scale_n``, ``v_max``: the observation layout and scales
  (``ObservationSpec``); ``m`` must be a multiple of ``decimation``.
- ``offset_n``: constant added to the reference to form the compared reference (the paper's
  reference offset), N. ``tolerance_n``: the ``within_tolerance`` threshold, N.
- ``stroke_penalty``: the stroke penalty per remaining sample (default 1, see Rewards).
- ``reward``: the reward part instead (default ``SquaredErrorReward(force_scale_n, stroke_penalty)``);
  its two methods must work elementwise on floats and arrays (the vector env calls them on arrays).
- ``obs_bound``: observation clip bound (in scaled units).

- ``action_hold``: samples each action is held for (default 1).
- ``split``: ``None`` (any seed), ``"train"``, ``"validation"`` or ``"test"`` (disjoint seed sets,
  :data:`TRAIN_SEEDS`, :data:`VALIDATION_SEEDS`, :data:`TEST_SEEDS`); only for synthetic references. ``reference_params``: parameters of
  ``references.synthetic`` (e.g. ``{"duration_s": 5, "amplitude": "high"}``), checked at ``make``.
- ``reward``: also ``"squared"`` or ``"relative"``.
- ``score``: report the score keys at episode end (one QP per reference, cached);
  ``score_hold=False`` scores against the unheld optimum (cheaper; a lower bound of the score).
- ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"``.

Kinds, parameter names, the split and the reward are checked at construction (``gymnasium.make``),
with the closest valid name suggested.

``reset(seed=..., options={"reference": array_or_Reference, "offset_n": float})`` overrides the
reference source and the offset for that episode only.

## Version History

* v1: the ``-v1`` family of :mod:`shaker_env.variants` (options ``action_hold``, ``split``,
  ``reference_params``, ``score``, ``reward="relative"``, render modes).
* v0: Initial version (unchanged: its defaults give the same episodes, rewards and observations).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shaker_env import references as _references
from shaker_env import score as _score
from shaker_env.model import STROKE_MODES, ShakerModel, StrokeMode
from shaker_env.observation import FORCE_SCALE_N, ObservationSpec
from shaker_env.params import ShakerParams
from shaker_env.references import SYNTHETIC_KINDS, Reference

#: The paper's maximum drive voltage (Table 4), V: the action scale.
V_MAX_V = 3.7
#: The paper's error tolerance, N.
TOLERANCE_N = 10.0
#: Default observation clip bound, in scaled units (10 x force_scale_n = 4 kN).
OBS_BOUND = 10.0
#: Render modes of the single env (``render()`` draws reference, force and displacement).
RENDER_MODES: tuple[str, ...] = ("rgb_array", "human")
#: At most this many frames per second in RecordVideo's files (one frame per step: the held
#: variants' 10 ms steps play in real time, ``ShakerForce-v0``'s 1 ms steps ten times slower).
RENDER_FPS = 100
#: Keys accepted in ``reset(options=...)`` by the single env.
RESET_OPTIONS: tuple[str, ...] = ("reference", "offset_n")


class EnvOptionError(ValueError):
    """An env argument, reset option or action is invalid; the message names it and what was expected."""


# -- the reference source ---------------------------------------------------------------------
class ReferenceSource(Protocol):
    """Anything called as ``source(rng, fs_hz, pad_samples)`` returning a ``Reference`` or a force array."""

    def __call__(self, rng: np.random.Generator, fs_hz: float, pad_samples: int) -> Reference | np.ndarray:
        ...


#: The test split's seeds (per kind): 1000 .. 1099. They include every Table 1 config's evaluation
#: seed (``configs/exp*.yaml``: 1001 .. 1016), so no benchmark reference is ever trained on.
TEST_SEEDS: range = range(1000, 1100)
#: The validation split's seeds (per kind): 2000 .. 2099, disjoint from the test and train seeds. Every
#: selection (early stop, best checkpoint, hyper-parameters) is made on it, never on the test split.
VALIDATION_SEEDS: range = range(2000, 2100)
#: The train split draws seeds uniformly from this range (disjoint from :data:`TEST_SEEDS` and
#: :data:`VALIDATION_SEEDS`).
TRAIN_SEEDS: range = range(10_000, 2**31 - 1)
#: Values of the ``split`` option.
SPLITS: tuple[str, ...] = ("train", "validation", "test")
#: The bounded splits' seed ranges (the train split draws from :data:`TRAIN_SEEDS`).
SPLIT_SEEDS: dict[str, range] = {"train": TRAIN_SEEDS, "validation": VALIDATION_SEEDS, "test": TEST_SEEDS}


@dataclass(frozen=True)
class SyntheticReferences:
    """A seeded sampler: each call draws a kind and a seed and returns ``references.synthetic(...)``.

    Args:
        kinds: synthetic kinds to draw from (uniformly).
        params: extra generator parameters passed to ``synthetic`` (e.g. ``{"amplitude": "low"}``).
        split: ``None`` (any seed in ``[0, 2**31 - 1)``, ``ShakerForce-v0``'s behaviour), ``"train"``
            (seeds from :data:`TRAIN_SEEDS`), ``"validation"`` (seeds from :data:`VALIDATION_SEEDS`) or
            ``"test"`` (seeds from :data:`TEST_SEEDS`): the three splits are disjoint, and each is
            reproducible from the reset seed.

    Kinds, parameter names and values are checked here, at construction (``gymnasium.make``), not at
    the first reset.
    """

    kinds: tuple[str, ...] = SYNTHETIC_KINDS
    params: dict[str, Any] = field(default_factory=dict)
    split: str | None = None

    def __post_init__(self) -> None:
        if not self.kinds or not all(isinstance(k, str) for k in self.kinds):
            raise EnvOptionError(f"reference: expected one or more synthetic kind names, got {self.kinds!r}")
        for kind in self.kinds:
            if kind not in SYNTHETIC_KINDS:
                close = difflib.get_close_matches(kind, SYNTHETIC_KINDS, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise EnvOptionError(f"reference: unknown synthetic kind {kind!r}{hint}; "
                                     f"valid: {', '.join(SYNTHETIC_KINDS)}")
            try:
                _references._resolve(kind, dict(self.params))
            except ValueError as exc:
                raise EnvOptionError(f"reference_params: {exc}") from None
        if self.split is not None and self.split not in SPLITS:
            close = difflib.get_close_matches(str(self.split), SPLITS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise EnvOptionError(f"split: expected None, 'train', 'validation' or 'test', got {self.split!r}{hint}")

    def draw_seed(self, rng: np.random.Generator) -> tuple[str, int]:
        """The ``(kind, seed)`` of the next reference (one kind draw, then one seed draw)."""
        kind = self.kinds[int(rng.integers(len(self.kinds)))]
        if self.split in ("test", "validation"):
            seeds = SPLIT_SEEDS[self.split]
            seed = seeds[int(rng.integers(len(seeds)))]
        elif self.split == "train":
            seed = int(rng.integers(TRAIN_SEEDS.start, TRAIN_SEEDS.stop))
        else:
            seed = int(rng.integers(2**31 - 1))
        return kind, seed

    def make(self, kind: str, seed: int, fs_hz: float = 1000.0, pad_samples: int = 500) -> Reference:
        """The reference of ``(kind, seed)`` with this sampler's parameters."""
        try:
            return _references.synthetic(kind, seed=seed, fs_hz=fs_hz, pad_samples=pad_samples, **self.params)
        except ValueError as exc:
            raise EnvOptionError(f"reference: {exc}") from None

    def enumerate(self, n: int) -> list[tuple[str, int]]:
        """The first ``n`` ``(kind, seed)`` pairs of the split in a fixed order (kinds cycling, seeds rising).

        The evaluation protocol: ``scripts/rl_evaluate.py`` plays exactly these. Only for ``split="test"``
        and ``"validation"`` is the list bounded (``len(kinds) * 100`` pairs).
        """
        seeds = SPLIT_SEEDS.get(self.split, range(2**31 - 1)) if self.split is not None else range(2**31 - 1)
        total = len(self.kinds) * len(seeds)
        if not 1 <= n <= total:
            raise EnvOptionError(f"n: expected 1 .. {total} references of this split, got {n!r}")
        return [(self.kinds[k % len(self.kinds)], seeds[k // len(self.kinds)]) for k in range(n)]

    @property
    def split_size(self) -> int | None:
        """How many references the split holds (``None`` for the unbounded train split and ``split=None``)."""
        if self.split in ("test", "validation"):
            return len(self.kinds) * len(SPLIT_SEEDS[self.split])
        return None

    def __call__(self, rng: np.random.Generator, fs_hz: float, pad_samples: int) -> Reference:
        """Draw one synthetic reference at ``fs_hz`` padded with ``pad_samples`` zeros."""
        kind, seed = self.draw_seed(rng)
        return self.make(kind, seed, fs_hz, pad_samples)


def as_reference(value: Any, fs_hz: float, pad_samples: int, name: str = "reference") -> Reference:
    """Validate a reference given as a ``Reference`` or a bare force array (N, at ``fs_hz``).

    A bare array is padded with ``pad_samples`` zeros at both ends (``references.pad``, as
    ``prepare`` does); a ``Reference`` is used as given and must be sampled at ``fs_hz``.

    Raises:
        EnvOptionError: naming ``name``, for a wrong type, shape, rate, an empty or non-finite signal.
    """
    if isinstance(value, Reference):
        if not math.isclose(float(value.fs_hz), fs_hz, rel_tol=1e-9):
            raise EnvOptionError(f"{name}: Reference sampled at {value.fs_hz} Hz, the model runs at {fs_hz} Hz")
        force = _force_array(value.force_n, f"{name}.force_n")
        return Reference(force, float(value.fs_hz), int(value.pad_samples), float(value.removed_offset_n),
                         dict(value.meta))
    if isinstance(value, (str, bytes, dict)) or not isinstance(value, (np.ndarray, Sequence)):
        raise EnvOptionError(f"{name}: expected a Reference or a 1-D array of forces in N, got {type(value).__name__}")
    force = _force_array(value, name)
    return Reference(_references.pad(force, pad_samples), float(fs_hz), int(pad_samples), 0.0,
                     {"source": "array"})


@dataclass(frozen=True)
class FixedReference:
    """A reference source that returns one validated reference every episode (picklable)."""

    reference: Reference

    def __call__(self, rng: np.random.Generator) -> Reference:
        """The fixed reference (``rng`` is not used)."""
        return self.reference


@dataclass(frozen=True)
class DrawnReference:
    """A reference source calling ``sampler(rng, fs_hz, pad_samples)`` and validating what it returns."""

    sampler: Callable[..., Any]
    fs_hz: float
    pad_samples: int

    def __call__(self, rng: np.random.Generator) -> Reference:
        """Draw and validate one reference."""
        return as_reference(self.sampler(rng, self.fs_hz, self.pad_samples), self.fs_hz, self.pad_samples,
                            name="reference (from the source)")


def reference_source(reference: Any, fs_hz: float, pad_samples: int, *, params: dict[str, Any] | None = None,
                     split: str | None = None) -> Callable[[np.random.Generator], Reference]:
    """The episode reference source for a ``reference`` argument, as ``draw(rng) -> Reference``.

    ``None``, a kind name or a sequence of kind names give a :class:`SyntheticReferences` sampler
    (with ``params`` and ``split``); a callable is called as ``reference(rng, fs_hz, pad_samples)``
    per episode; anything else is one fixed reference (validated now by :func:`as_reference`). The
    sources are plain objects, so an env pickles.
    """
    synthetic_only = params or split is not None
    if reference is None:
        sampler: Callable[..., Any] = SyntheticReferences(params=dict(params or {}), split=split)
    elif isinstance(reference, str):
        sampler = SyntheticReferences((reference,), dict(params or {}), split)
    elif isinstance(reference, (list, tuple)) and reference and all(isinstance(k, str) for k in reference):
        sampler = SyntheticReferences(tuple(reference), dict(params or {}), split)
    elif synthetic_only and not isinstance(reference, SyntheticReferences):
        raise EnvOptionError("split / reference_params: only apply to synthetic references (reference=None, "
                             f"a kind or kinds), got a {type(reference).__name__}")
    elif callable(reference) and not isinstance(reference, (np.ndarray, Reference)):
        sampler = reference
    else:
        return FixedReference(as_reference(reference, fs_hz, pad_samples))
    return DrawnReference(sampler, float(fs_hz), int(pad_samples))


def _force_array(value: Any, name: str) -> np.ndarray:
    try:
        force = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise EnvOptionError(f"{name}: expected numbers (forces in N), got {type(value).__name__}") from None
    if force.ndim != 1:
        raise EnvOptionError(f"{name}: expected a 1-D array of forces, got shape {force.shape}")
    if force.size == 0:
        raise EnvOptionError(f"{name}: the reference is empty")
    if not np.all(np.isfinite(force)):
        raise EnvOptionError(f"{name}: the reference contains NaN or infinite samples")
    return force


def as_offset(value: Any, name: str = "offset_n") -> float:
    """A finite offset in N as a Python float, or ``EnvOptionError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise EnvOptionError(f"{name}: expected a number (N), got {type(value).__name__}")
    if not math.isfinite(float(value)):
        raise EnvOptionError(f"{name}: expected a finite offset in N, got {value!r}")
    return float(value)


def check_options(options: dict[str, Any] | None, valid: Sequence[str]) -> dict[str, Any]:
    """``options`` as a dict after checking its keys against ``valid`` (suggesting the closest key)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise EnvOptionError(f"options: expected a dict, got {type(options).__name__}")
    for key in options:
        if key not in valid:
            close = difflib.get_close_matches(str(key), valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise EnvOptionError(f"options: unknown key {key!r}{hint}; valid keys: {list(valid)}")
    return options


# -- the reward ---------------------------------------------------------------------------------
class Reward(Protocol):
    """The reward part; both methods must work elementwise on Python floats and numpy arrays."""

    def __call__(self, error_n: Any) -> Any:
        """Reward of a sample whose force error is ``error_n`` (N)."""
        ...

    def stroke_violation(self, samples_left: Any) -> Any:
        """Extra reward (<= 0) of the step that violates the stroke, ``samples_left`` counting it."""
        ...


@dataclass(frozen=True)
class SquaredErrorReward:
    """``-(error / force_scale_n)^2`` per sample; a stroke violation adds ``-stroke_penalty * samples_left``."""

    force_scale_n: float = FORCE_SCALE_N
    stroke_penalty: float = 1.0

    def __post_init__(self) -> None:
        if not self.force_scale_n > 0:
            raise EnvOptionError(f"force_scale_n: expected > 0, got {self.force_scale_n!r}")
        if not self.stroke_penalty >= 0:
            raise EnvOptionError(f"stroke_penalty: expected >= 0, got {self.stroke_penalty!r}")

    def __call__(self, error_n: Any) -> Any:
        """``-(error_n / force_scale_n)^2`` (written as a product so floats and arrays round alike)."""
        e = error_n / self.force_scale_n
        return -(e * e)

    def stroke_violation(self, samples_left: Any) -> Any:
        """``-stroke_penalty * samples_left``."""
        return -self.stroke_penalty * samples_left

    def sample(self, error_n: Any, reference_n: Any, mean_square_n2: Any) -> Any:
        """The per-sample term of a held step: ``self(error_n)`` (the reference is not used)."""
        e = error_n / self.force_scale_n
        return -(e * e)


@dataclass(frozen=True)
class RelativeErrorReward:
    """The squared-error *improvement over doing nothing*, relative to the episode's reference power.

    Per sample ``(F_ref^2 - (F - F_ref)^2) / ms_ref`` with ``ms_ref = max(mean(F_ref^2), 1 N^2)`` over
    the episode; a step's reward is the mean over the samples it holds, so a perfect step earns 1,
    zero drive earns 0 and a step twice as wrong as doing nothing earns about -3. The return of a
    whole episode is ``n_steps (1 - (rmse / rmse_zero)^2)``, monotone in the score. A stroke violation
    adds ``-stroke_penalty x steps_left`` (this and every remaining step): with the default 1 a crash
    forfeits what a perfect rest of the episode would earn, so a crash never beats zero drive.
    """

    stroke_penalty: float = 1.0

    def __post_init__(self) -> None:
        if not self.stroke_penalty >= 0:
            raise EnvOptionError(f"stroke_penalty: expected >= 0, got {self.stroke_penalty!r}")

    def __call__(self, error_n: Any) -> Any:
        """Not defined without the reference: this reward is only used by held steps (``sample``)."""
        raise TypeError("RelativeErrorReward needs the reference: the env calls sample()")

    def stroke_violation(self, samples_left: Any) -> Any:
        """``-stroke_penalty * steps_left``."""
        return -self.stroke_penalty * samples_left

    def sample(self, error_n: Any, reference_n: Any, mean_square_n2: Any) -> Any:
        """``(reference_n^2 - error_n^2) / mean_square_n2``, elementwise."""
        return (reference_n * reference_n - error_n * error_n) / mean_square_n2


#: Names accepted by the ``reward`` argument.
REWARDS: tuple[str, ...] = ("squared", "relative")


# -- the shared task: model, observation, reward and reference handling -------------------------
@dataclass
class Episode:
    """One episode's reference, prepared for stepping.

    Attributes:
        reference: the reference as drawn (before the offset).
        offset_n: the offset added to it, N.
        reference_n: the compared reference ``reference.force_n + offset_n``, float64, shape ``(n,)``.
        reference_obs: ``reference_n / force_scale_n`` clipped to the observation bound, float32,
            shape ``(n + m,)`` (zeros past the end, so every future window is a plain slice).
        mean_square_n2: ``max(mean(reference_n^2), 1)``, N^2 (the relative reward's normaliser).

    With ``action_hold = h > 1`` the compared reference is extended with zeros to a multiple of ``h``.
    """

    reference: Reference
    offset_n: float
    reference_n: np.ndarray
    reference_obs: np.ndarray
    mean_square_n2: float = 1.0

    @property
    def n(self) -> int:
        """Episode length in samples (steps)."""
        return int(self.reference_n.size)


class ShakerTask:
    """The parts both envs share: the model, the observation layout, the reward and the references.

    Args are those of :class:`ShakerForceEnv` (see the module docstring).
    """

    def __init__(
        self,
        reference: Any = None,
        *,
        model: ShakerModel | None = None,
        params: ShakerParams | dict[str, Any] | None = None,
        stroke_mode: StrokeMode | None = None,
        fs_hz: float | None = None,
        m: int = 500,
        decimation: int = 1,
        force_scale_n: float = FORCE_SCALE_N,
        v_max: float = V_MAX_V,
        offset_n: float = 0.0,
        tolerance_n: float = TOLERANCE_N,
        reward: Reward | str | None = None,
        stroke_penalty: float | None = None,
        obs_bound: float = OBS_BOUND,
        action_hold: int = 1,
        split: str | None = None,
        reference_params: dict[str, Any] | None = None,
        score: bool = False,
        score_hold: bool = True,
        plant: dict[str, Any] | None = None,
    ) -> None:
        self.model = self._build_model(model, params, stroke_mode, fs_hz, plant)
        if isinstance(action_hold, bool) or not isinstance(action_hold, (int, np.integer)) or action_hold < 1:
            raise EnvOptionError(f"action_hold: expected an integer >= 1 (samples per action), got {action_hold!r}")
        self.action_hold = int(action_hold)
        if reference_params is not None and not isinstance(reference_params, dict):
            raise EnvOptionError(f"reference_params: expected a dict of synthetic() parameters, got "
                                 f"{type(reference_params).__name__}")
        if not isinstance(score, bool) or not isinstance(score_hold, bool):
            raise EnvOptionError(f"score / score_hold: expected True or False, got {score!r} / {score_hold!r}")
        self.score = score
        self.score_hold = score_hold
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)):
            raise EnvOptionError(f"m: expected an integer window length, got {m!r}")
        if isinstance(decimation, bool) or not isinstance(decimation, (int, np.integer)):
            raise EnvOptionError(f"decimation: expected an integer stride, got {decimation!r}")
        try:
            self.spec = ObservationSpec(int(m), int(decimation), float(force_scale_n), float(v_max))
        except ValueError as exc:
            raise EnvOptionError(str(exc)) from None
        if not (isinstance(obs_bound, (int, float)) and obs_bound >= 1.0 and math.isfinite(obs_bound)):
            raise EnvOptionError(f"obs_bound: expected a finite bound >= 1 (scaled units), got {obs_bound!r}")
        if not (isinstance(tolerance_n, (int, float)) and tolerance_n > 0):
            raise EnvOptionError(f"tolerance_n: expected > 0 (N), got {tolerance_n!r}")
        self.obs_bound = float(obs_bound)
        self.tolerance_n = float(tolerance_n)
        self.offset_n = as_offset(offset_n)
        penalty = 1.0 if stroke_penalty is None else float(stroke_penalty)
        if reward is None or reward == "squared":
            self.reward: Reward = SquaredErrorReward(float(force_scale_n), penalty)
        elif reward == "relative":
            self.reward = RelativeErrorReward(penalty)
        elif isinstance(reward, str):
            close = difflib.get_close_matches(reward, REWARDS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise EnvOptionError(f"reward: unknown reward {reward!r}{hint}; valid: {', '.join(REWARDS)} or a Reward")
        elif stroke_penalty is not None:
            raise EnvOptionError("give either reward or stroke_penalty, not both (the reward part has its own penalty)")
        else:
            self.reward = reward
        #: whether the env steps the general (held, relative) path rather than the v0 fast path
        self.held = self.action_hold > 1 or not isinstance(self.reward, SquaredErrorReward)
        self.draw = reference_source(reference, self.model.fs_hz, self.spec.m, params=reference_params, split=split)

        self.v_limit_v = self.model.params.v_limit_v
        self.stroke_m = self.model.params.stroke_m
        #: the largest drive an action can give, V
        self.v_clip_v = min(self.spec.v_max, self.v_limit_v)
        self.single_observation_space = spaces.Box(-self.obs_bound, self.obs_bound, (self.spec.size,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    @staticmethod
    def _build_model(model: ShakerModel | None, params: Any, stroke_mode: str | None,
                     fs_hz: float | None, plant: Any = None) -> ShakerModel:
        if plant is not None:
            if model is not None:
                raise EnvOptionError("give either model or plant, not both (the plant is built around params)")
            from shaker_env.plant import SimulatedPlant

            nominal = ShakerModel._params_of(params) if params is not None else ShakerParams()
            try:
                sim = SimulatedPlant.from_spec(plant, nominal, 1000.0 if fs_hz is None else fs_hz)
            except ValueError as exc:
                raise EnvOptionError(str(exc)) from None
            mode = "terminate" if stroke_mode is None else stroke_mode
            if mode not in STROKE_MODES:
                raise EnvOptionError(f"stroke_mode: expected one of {STROKE_MODES}, got {mode!r}")
            # The episode steps the plant's dynamics (mismatch, gain, latency, base); its sensor noise
            # is not applied to the observations.
            return ShakerModel(sim.params, fs_hz=sim.fs_hz, stroke_mode=mode, base=sim.base)  # type: ignore[arg-type]
        if model is not None:
            if not isinstance(model, ShakerModel):
                raise EnvOptionError(f"model: expected a ShakerModel, got {type(model).__name__}")
            given = [k for k, v in (("params", params), ("stroke_mode", stroke_mode), ("fs_hz", fs_hz)) if v is not None]
            if given:
                raise EnvOptionError(f"give either model or {', '.join(given)}, not both (the model already fixes them)")
            return model
        if isinstance(params, dict):
            params = ShakerParams.from_dict(params, source="params")
        elif params is not None and not isinstance(params, ShakerParams):
            raise EnvOptionError(f"params: expected ShakerParams or a dict of its fields, got {type(params).__name__}")
        mode = "terminate" if stroke_mode is None else stroke_mode
        if mode not in STROKE_MODES:
            raise EnvOptionError(f"stroke_mode: expected one of {STROKE_MODES}, got {mode!r}")
        return ShakerModel(params, fs_hz=1000.0 if fs_hz is None else fs_hz, stroke_mode=mode)  # type: ignore[arg-type]

    @property
    def terminate_on_stroke(self) -> bool:
        """Whether a stroke violation ends the episode (``stroke_mode == "terminate"``)."""
        return self.model.stroke_mode == "terminate"

    def episode(self, rng: np.random.Generator, reference: Any = None, offset_n: Any = None,
                name: str = "options", draw: Callable[[np.random.Generator], Reference] | None = None,
                default_offset_n: float | None = None) -> Episode:
        """Prepare an episode: the given (or drawn) reference plus the given (or default) offset.

        Args:
            rng: drives the reference source (not used when ``reference`` is given).
            reference: this episode's reference (``Reference`` or force array), else drawn.
            offset_n: this episode's offset, N, else ``default_offset_n`` (else the task's).
            name: what error messages call the options.
            draw: the reference source to use instead of the task's (the vector env's per-env sources).
        """
        draw = self.draw if draw is None else draw
        ref = draw(rng) if reference is None else as_reference(
            reference, self.model.fs_hz, self.spec.m, name=f"{name}['reference']")
        if offset_n is not None:
            offset = as_offset(offset_n, f"{name}['offset_n']")
        else:
            offset = self.offset_n if default_offset_n is None else default_offset_n
        reference_n = ref.force_n + offset
        extra = -reference_n.size % self.action_hold
        if extra:
            reference_n = np.concatenate([reference_n, np.zeros(extra)])
        scaled = np.zeros(reference_n.size + self.spec.m)
        np.divide(reference_n, self.spec.force_scale_n, out=scaled[: reference_n.size])
        np.clip(scaled, -self.obs_bound, self.obs_bound, out=scaled)
        mean_square = max(float(np.dot(reference_n, reference_n)) / reference_n.size, 1.0)
        return Episode(ref, offset, reference_n, scaled.astype(np.float32), mean_square)


class WindowBuffer:
    """The observations of ``num`` envs as strided views into rows of one float32 buffer.

    Each row holds, from a start ``p`` common to all rows, the full-rate window of ``3 m`` samples
    ``[F_ref[i-d+1 .. i+m-d] | V[i-m .. i-1] | F[i-m .. i-1]]`` (scaled); the observation is the view
    ``z[:, p+d-1 : p+3m : d]``, which picks exactly the entries of ``ObservationSpec``'s layout.
    Stepping shifts every segment left by one sample, so advancing ``p`` by one and writing the three
    new segment ends (at ``p+m-1``, ``p+2m-1``, ``p+3m-1`` of the new start) updates every window
    in O(1). When ``p`` reaches the end of the buffer, the windows are copied back to the start.

    ``num=None`` keeps a single 1-D row (the single env).
    """

    def __init__(self, spec: ObservationSpec, num: int | None, spare: int | None = None) -> None:
        self.spec = spec
        self.m, self.d, self.width = spec.m, spec.decimation, 3 * spec.m
        spare = max(self.width, 1024) if spare is None else spare
        self.length = self.width + spare  # spare >= width keeps the wrap copy free of overlap
        self.z = np.zeros(self.length if num is None else (num, self.length), dtype=np.float32)
        self.p = 0

    def start(self, rows: Any, reference_obs: np.ndarray) -> None:
        """Write fresh-episode windows (at rest, reference from sample 0) into ``rows`` at the current start.

        Args:
            rows: a row index or index array (ignored for the 1-D single-env buffer).
            reference_obs: scaled references, ``(>= m,)`` or ``(len(rows), >= m)``.
        """
        m, d, p = self.m, self.d, self.p
        head = () if self.z.ndim == 1 else (rows,)
        self.z[(*head, slice(p, p + self.width))] = 0.0
        self.z[(*head, slice(p + d - 1, p + m))] = reference_obs[..., : m - d + 1]

    def advance(self, reference_next: Any, drive_scaled: Any, force_scaled: Any) -> None:
        """Shift all windows by one sample, appending the new segment ends (scalars or ``(num,)``)."""
        if self.p + self.width >= self.length:
            self.z[..., : self.width] = self.z[..., self.p: self.p + self.width]
            self.p = 0
        self.p += 1
        end = self.p + self.m - 1
        z = self.z
        z[..., end] = reference_next
        z[..., end + self.m] = drive_scaled
        z[..., end + 2 * self.m] = force_scaled

    def view(self) -> np.ndarray:
        """The current observations (a view: overwritten by the next ``advance``)."""
        return self.z[..., self.p + self.d - 1: self.p + self.width: self.d]


# -- the environment ----------------------------------------------------------------------------
class ShakerForceEnv(gym.Env[np.ndarray, np.ndarray]):
    """Replicate a reference force with an inertial shaker, one drive sample per step.

    See the module docstring for spaces, reward, episode end and arguments (``reference`` and the
    keyword arguments of :class:`ShakerTask`).

    Attributes:
        task: the shared parts (:class:`ShakerTask`): ``model``, ``spec``, ``reward``, ``draw``.
        model: the :class:`ShakerModel` stepped.
        observation_spec: the :class:`ObservationSpec` whose ``build`` the observation equals.
        episode: the current :class:`Episode` (reference as drawn, offset, compared reference).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(self, reference: Any = None, *, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            close = difflib.get_close_matches(str(render_mode), RENDER_MODES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise EnvOptionError(f"render_mode: expected None or one of {RENDER_MODES}, got {render_mode!r}{hint}")
        self.render_mode = render_mode
        self.task = ShakerTask(reference, **kwargs)
        # one frame per step, at most RENDER_FPS (a 1-sample step would ask an encoder for 1000 fps)
        self.metadata = {**self.metadata,
                         "render_fps": min(RENDER_FPS, self.task.model.fs_hz / self.task.action_hold)}
        self.model = self.task.model
        self.observation_spec = self.task.spec
        self.observation_space = self.task.single_observation_space
        self.action_space = self.task.single_action_space

        spec = self.observation_spec
        self._m, self._d = spec.m, spec.decimation
        self._inv_scale = 1.0 / spec.force_scale_n
        self._inv_v = 1.0 / spec.v_max
        self._v_max = spec.v_max
        self._bound = self.task.obs_bound
        self._v_limit = self.task.v_limit_v
        self._stroke = self.task.stroke_m
        self._terminate = self.task.terminate_on_stroke
        self._tolerance = self.task.tolerance_n
        self._reward = self.task.reward
        self._hold = self.task.action_hold
        self._held = self.task.held
        self._score = self.task.score
        self._v_clip = min(spec.v_max, self._v_limit)
        self._mass = self.model.params.moving_mass_kg
        # The 3-state update with Python floats from the model's own discrete matrices: numpy's call
        # overhead on 3x3 arrays would cost more than the whole step (endstop mode uses model.step).
        ad, bd = self.model.ad, self.model.bd
        self._coef = tuple(float(c) for c in (*ad.ravel(), *bd[:, 0]))
        # the float fast path is the 3-state linear system; a latency or end stops go through model.step
        self._linear = self.model.stroke_mode != "endstop" and self.model.n_delay == 0
        self._next_offset = spec.m - spec.decimation + 1  # sample appended to the future window, from i
        self._window = WindowBuffer(spec, None)
        self._episode: Episode | None = None
        self._ended = True
        self._i = 0
        self._renderer: Any = None

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; ``options`` may give ``reference`` and ``offset_n`` for this episode."""
        super().reset(seed=seed)
        opts = check_options(options, RESET_OPTIONS)
        ep = self.task.episode(self.np_random, opts.get("reference"), opts.get("offset_n"))
        self._episode = ep
        n = ep.n
        self._ref_list = ep.reference_n.tolist()
        self._ref_obs = ep.reference_obs
        self._n = n
        self._i = 0
        self._state = (0.0,) * self.model.n_states
        self._drive_v = np.zeros(n)
        self._force_n = np.zeros(n)
        self._disp_m = np.zeros(n)
        self._ended = False
        self._window.start(None, ep.reference_obs)
        if self.render_mode == "human":
            self.render()
        return self._window.view().copy(), {"offset_n": ep.offset_n, "n_samples": n}

    def _action_volts(self, action: Any) -> float:
        """The drive (V) of one action: exactly one finite-or-clipped number, scaled and clipped."""
        if type(action) is np.ndarray:
            if action.shape == (1,):
                a = float(action[0])
            elif action.size == 1:
                a = float(action.reshape(-1)[0])
            else:
                raise EnvOptionError(f"action: expected shape (1,) (one drive value in [-1, 1]), got shape {action.shape}")
        elif isinstance(action, (float, int, np.floating, np.integer)) and not isinstance(action, bool):
            a = float(action)
        else:
            try:
                arr = np.asarray(action, dtype=float)
            except (TypeError, ValueError):
                raise EnvOptionError(f"action: expected a number in [-1, 1] of shape (1,), got {action!r}") from None
            if arr.size != 1:
                raise EnvOptionError(f"action: expected shape (1,) (one drive value in [-1, 1]), got shape {arr.shape}")
            a = float(arr.reshape(-1)[0])
        if math.isnan(a):
            raise EnvOptionError("action: expected a number in [-1, 1], got NaN")
        # a * v_max clipped to +-min(v_max, v_limit): the same as clipping a to [-1, 1], then V to the
        # amplifier's limit, in the vector env's operations
        volts = a * self._v_max
        if volts > self._v_clip:
            volts = self._v_clip
        elif volts < -self._v_clip:
            volts = -self._v_clip
        return volts

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action (held for ``action_hold`` samples); returns ``(obs, reward, terminated, truncated, info)``."""
        if self._ended:
            raise RuntimeError("step() called on a finished (or never started) episode: call reset() first")
        volts = self._action_volts(action)
        if self._held:
            return self._step_held(volts)

        force, nx = self._advance(volts)

        i = self._i
        ref = self._ref_list[i]
        error = force - ref
        reward = self._reward(error)
        violated = nx > self._stroke or nx < -self._stroke
        terminated = violated and self._terminate
        if terminated:
            reward += self._reward.stroke_violation(self._n - i)
        self._i = i + 1
        truncated = self._i == self._n and not terminated
        self._ended = terminated or truncated
        self._record(i, volts, force, nx)
        return self._close_step(force, ref, volts, nx, error, violated, reward, terminated, truncated,
                                i if terminated else None)

    def _step_held(self, volts: float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One action held for ``action_hold`` samples (the general path: any hold, any reward).

        The step's reward is the mean of the reward's per-sample terms over the held samples; the
        whole hold is simulated even when the stroke is left within it (so that the native vector env,
        which steps all envs together, gives the same observation); a violation terminates the
        episode at the end of the step with ``stroke_violation(steps_left)``, ``steps_left`` counting
        this step.
        """
        hold = self._hold
        i0 = self._i
        ms = self._episode.mean_square_n2  # type: ignore[union-attr]
        sample = self._reward.sample
        total = 0.0
        crash: int | None = None
        force = nx = ref = error = 0.0
        for i in range(i0, i0 + hold):
            force, nx = self._advance(volts)
            ref = self._ref_list[i]
            error = force - ref
            total += sample(error, ref, ms)
            if crash is None and (nx > self._stroke or nx < -self._stroke):
                crash = i
            self._record(i, volts, force, nx)
        reward = total / hold
        violated = crash is not None
        terminated = violated and self._terminate
        if terminated:
            reward += self._reward.stroke_violation((self._n - i0) // hold)
        self._i = i0 + hold
        truncated = self._i == self._n and not terminated
        self._ended = terminated or truncated
        return self._close_step(force, ref, volts, nx, error, violated, reward, terminated, truncated,
                                crash if terminated else None)

    def _record(self, i: int, volts: float, force: float, nx: float) -> None:
        """Keep sample ``i``'s signals and move the observation window on (the force clipped to the bound)."""
        self._drive_v[i] = volts
        self._force_n[i] = force
        self._disp_m[i] = nx
        f_scaled = force * self._inv_scale
        if f_scaled > self._bound:
            f_scaled = self._bound
        elif f_scaled < -self._bound:
            f_scaled = -self._bound
        self._window.advance(self._ref_obs[i + self._next_offset], volts * self._inv_v, f_scaled)

    def _advance(self, volts: float) -> tuple[float, float]:
        """One sample of the shaker: ``(force_n, displacement_m)`` after it (the state is kept as floats)."""
        if self._linear:
            x, v, acc = self._state
            c = self._coef
            # the rows of ad @ [x, v, a] + bd[:, 0] V, summed in the order of ShakerModel.step
            nx = x * c[0] + v * c[1] + acc * c[2] + volts * c[9]
            nv = x * c[3] + v * c[4] + acc * c[5] + volts * c[10]
            na = x * c[6] + v * c[7] + acc * c[8] + volts * c[11]
            self._state = (nx, nv, na)
            return self._mass * na, nx
        state, f_arr, x_arr = self.model.step(np.array(self._state), volts)
        self._state = tuple(state.tolist())
        return float(f_arr), float(x_arr)

    def _close_step(self, force: float, ref: float, volts: float, nx: float, error: float, violated: bool,
                    reward: float, terminated: bool, truncated: bool,
                    crash: int | None) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """The step's ``info``, the episode's score at its end, the frame, and the return tuple."""
        info = {
            "force_n": force,
            "reference_n": ref,
            "voltage_v": volts,
            "displacement_m": nx,
            "error_n": error,
            "within_tolerance": -self._tolerance < error < self._tolerance,
            "stroke_violated": violated,
        }
        if self._ended:
            self._finish(info, crash)
        if self.render_mode == "human":
            self.render()
        return self._window.view().copy(), float(reward), terminated, truncated, info

    def _finish(self, info: dict[str, Any], crash: int | None) -> None:
        """Add the episode's score keys (``shaker_env.score``) to the last step's ``info``."""
        if not self._score:
            return
        ep = self._episode
        assert ep is not None
        sse = _score.crash_sse_n2(ep.reference_n, self._force_n[: self._i], crash)
        info.update(_score.score_info(self.task, ep.reference_n, sse, _score.episode_key(ep)))

    def render(self) -> np.ndarray | None:
        """The last :data:`RENDER_WINDOW_S` of the episode as an RGB frame (``"rgb_array"``) or in a window.

        Top: the compared reference (black) and the shaker's force (blue), N; bottom: the moving
        mass's displacement (orange) within the stroke (grey lines at +-stroke). ``"rgb_array"``
        returns a ``(RENDER_HEIGHT, RENDER_WIDTH, 3)`` uint8 array drawn with numpy (no figure per
        frame: a few ms); ``"human"`` shows the same frame with matplotlib.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode: make the env with render_mode='rgb_array'")
            return None
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def _frame(self) -> np.ndarray:
        from shaker_env.render import draw_frame

        if self._episode is None:
            return draw_frame(np.zeros(1), np.zeros(0), np.zeros(0), 0, self._stroke, self.model.fs_hz)
        return draw_frame(self._episode.reference_n, self._force_n, self._disp_m, self._i, self._stroke,
                          self.model.fs_hz)

    def _show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._renderer is None:
            plt.ion()
            fig, ax = plt.subplots(figsize=(frame.shape[1] / 100, frame.shape[0] / 100))
            ax.set_axis_off()
            self._renderer = (fig, ax.imshow(frame))
        fig, image = self._renderer
        image.set_data(frame)
        fig.canvas.draw_idle()
        plt.pause(1e-3)

    def close(self) -> None:
        """Close the ``"human"`` window, if any."""
        if self._renderer is not None:
            import matplotlib.pyplot as plt

            plt.close(self._renderer[0])
            self._renderer = None
        super().close()

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_renderer"] = None  # a matplotlib window does not pickle
        return state

    # -- extras -----------------------------------------------------------------------------
    @property
    def episode(self) -> Episode | None:
        """The current episode's reference and offset (``None`` before the first reset)."""
        return self._episode

    def episode_signals(self) -> dict[str, np.ndarray]:
        """The episode so far: ``reference_n`` (whole, compared), ``drive_v``, ``force_n``, ``displacement_m``.

        ``drive_v``/``force_n``/``displacement_m`` hold the ``i`` samples stepped so far (copies).
        """
        if self._episode is None:
            raise RuntimeError("episode_signals() before reset()")
        i = self._i
        return {"reference_n": self._episode.reference_n.copy(), "drive_v": self._drive_v[:i].copy(),
                "force_n": self._force_n[:i].copy(), "displacement_m": self._disp_m[:i].copy()}
