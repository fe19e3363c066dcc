"""The sensor error model: what a MEMS sensor reports for a true signal, vectorized.

One sensor (a gyroscope, an accelerometer or a magnetometer, three axes) is described by a
:class:`~armtrack.device.profiles.SensorSpec` (the datasheet figures) and a :class:`SensorErrors`
(the errors of one particular unit, drawn once from the spec by :func:`draw_errors`).
:func:`measure` turns a true signal into what the unit reports; :func:`calibration_truth`
gives the correction that undoes the unit's linear errors, which is what
``armtrack calibrate`` fits and what the simulator records as truth.

All arrays are float64 in SI units (rad/s, m/s^2, T); ``n`` is the number of samples. All
randomness comes from the :class:`numpy.random.Generator` passed in, so a seed reproduces a
run. No per-sample Python loop anywhere.

The model
---------
For a gyroscope or accelerometer, with ``x`` the true signal (n, 3), ``t`` the sample times::

    v[i] = M @ x[i] + b + d(t[i]) + w[i]
    y[i] = quantize(clip(v[i], -range, +range))

- ``M`` (3, 3): scale and misalignment, ``M = I + diag(scale errors) + cross-axis terms``;
- ``b`` (3,): turn-on bias;
- ``d(t)`` (3,): bias drift, a Wiener process with ``d(t[0]) = 0`` and
  ``Var d(t) = bias_random_walk**2 * (t - t[0])``, built as the cumulative sum of
  ``bias_random_walk * sqrt(dt) * N(0, 1)`` increments;
- ``w[i]``: white noise, ``N(0, sigma_i**2)`` per axis with
  ``sigma_i = noise_density * sqrt(1 / dt_i)``, ``dt_i`` the actual spacing before sample ``i``
  (the spacing after it for the first sample; ``1 / rate_hz`` for a single sample);
- clipping at +-range (the sample is flagged ``saturated`` when any axis of ``v`` lies outside);
- quantization to a ``bits``-bit two's-complement ADC spanning [-range, +range]:
  ``LSB = 2 * range / 2**bits``, ``y = LSB * clip(round(v / LSB), -2**(bits-1), 2**(bits-1) - 1)``.
  So every output is a whole number of LSBs, zero is a level, the negative rail reads exactly
  ``-range`` and the positive rail ``range - LSB`` (like the int16 code 32767).

For a magnetometer the field is first distorted by the board, then measured as above::

    f[i] = S @ x[i] + h                  (S soft iron, symmetric positive definite; h hard iron)
    v[i] = M @ f[i] + b + d(t[i]) + w[i]
         = (M @ S) @ x[i] + (M @ h + b) + d(t[i]) + w[i]

Calibration truth (exact inverse of the linear part)
----------------------------------------------------
- gyroscope, accelerometer: ``calibrated = A @ (raw - c)`` with ``c = b`` and ``A = inv(M)``,
  reported as ``{"bias": c, "matrix": A}``;
- magnetometer: ``calibrated = A @ (raw - c)`` with ``c = M @ h + b`` and
  ``A = inv(M @ S) = inv(S) @ inv(M)``, reported as ``{"hard_iron": c, "soft_iron": A}``.

Applied to a measurement without noise, drift, saturation or quantization, this returns the
true signal up to float rounding. Note for fitters: a sphere/ellipsoid fit of magnetometer
data sees only ``|A @ (raw - c)|``, so it recovers ``A`` up to a rotation on the left
(``R @ A``); a fit that forces ``A`` symmetric finds the symmetric polar factor of this ``A``.
The turn-on bias is the truth; the drift ``d(t)`` is recorded separately
(:attr:`Measurement.bias_drift`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.device.profiles import MagSpec, SensorSpec
from armtrack.errors import ArmtrackError

#: Soft-iron draws are projected so that no eigenvalue falls below this (keeps S SPD and
#: well conditioned even for a large soft_iron_sigma).
SOFT_IRON_MIN_EIGENVALUE = 0.5


def _frozen_array(value, shape, name) -> np.ndarray:
    a = np.array(value, dtype=np.float64)  # a copy
    if a.shape != shape:
        raise ArmtrackError(f"sensor errors: {name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ArmtrackError(f"sensor errors: {name} must be finite")
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class SensorErrors:
    """The drawn (actual) errors of one sensor unit; arrays are read-only float64 copies.

    Attributes
    ----------
    bias:
        (3,) turn-on bias, SI, added after ``matrix`` (output-referred).
    matrix:
        (3, 3) scale and misalignment, dimensionless: ``measured = matrix @ input``;
        diagonal = 1 + scale error, off-diagonal = cross-axis sensitivity (rad).
    hard_iron:
        Magnetometer only, else None: (3,) hard-iron field, T, in the sensor frame.
    soft_iron:
        Magnetometer only, else None: (3, 3) symmetric positive definite soft-iron matrix;
        the sensor sees ``soft_iron @ true_field + hard_iron``.
    """

    bias: np.ndarray
    matrix: np.ndarray
    hard_iron: np.ndarray | None = None
    soft_iron: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "bias", _frozen_array(self.bias, (3,), "bias"))
        object.__setattr__(self, "matrix", _frozen_array(self.matrix, (3, 3), "matrix"))
        if (self.hard_iron is None) != (self.soft_iron is None):
            raise ArmtrackError("sensor errors: give both hard_iron and soft_iron, or neither")
        if self.hard_iron is not None:
            object.__setattr__(self, "hard_iron", _frozen_array(self.hard_iron, (3,), "hard_iron"))
            s = _frozen_array(self.soft_iron, (3, 3), "soft_iron")
            if not np.allclose(s, s.T, rtol=0.0, atol=1e-12) or np.linalg.eigvalsh(s).min() <= 0:
                raise ArmtrackError("sensor errors: soft_iron must be symmetric positive definite")
            object.__setattr__(self, "soft_iron", s)

    @property
    def magnetometer(self) -> bool:
        """True when the errors include hard and soft iron."""
        return self.hard_iron is not None

    def linear(self) -> tuple[np.ndarray, np.ndarray]:
        """``(G, c)`` of the whole linear model ``v = G @ x + c`` (before drift and noise).

        ``G = matrix`` and ``c = bias`` for a gyroscope or accelerometer;
        ``G = matrix @ soft_iron`` and ``c = matrix @ hard_iron + bias`` for a magnetometer.
        """
        if self.magnetometer:
            return self.matrix @ self.soft_iron, self.matrix @ self.hard_iron + self.bias
        return self.matrix.copy(), self.bias.copy()


@dataclass(frozen=True, eq=False)
class Measurement:
    """What :func:`measure` returns.

    Attributes
    ----------
    values:
        (n, 3) what the sensor reports, SI (clipped and quantized).
    saturated:
        (n,) bool: any axis of the sample was clipped at +-range.
    bias_drift:
        (n, 3) the random-walk part of the bias, SI (zero at the first sample), for the truth
        record: the bias at sample i is ``errors.bias + bias_drift[i]``.
    """

    values: np.ndarray
    saturated: np.ndarray
    bias_drift: np.ndarray


def no_errors(*, magnetometer: bool = False) -> SensorErrors:
    """The errors of an ideal sensor: zero bias, identity matrix (and no hard/soft iron)."""
    if magnetometer:
        return SensorErrors(np.zeros(3), np.eye(3), np.zeros(3), np.eye(3))
    return SensorErrors(np.zeros(3), np.eye(3))


def draw_errors(spec: SensorSpec, rng: np.random.Generator, *,
                magnetometer: bool | None = None) -> SensorErrors:
    """Draw the errors of one unit from its spec (all Gaussian, zero mean).

    - bias: ``N(0, bias_sigma**2)`` per axis;
    - matrix: ``I + diag(N(0, scale_sigma**2))`` plus ``N(0, misalignment_sigma**2)`` in each
      of the six off-diagonal elements;
    - magnetometer: hard iron ``N(0, hard_iron_sigma**2)`` per axis; soft iron ``I + E``
      with ``E`` symmetric, its six independent elements (diagonal and upper triangle)
      ``N(0, soft_iron_sigma**2)``, eigenvalues floored at
      :data:`SOFT_IRON_MIN_EIGENVALUE` (never reached for realistic sigmas).

    ``magnetometer`` defaults to whether ``spec`` is a :class:`~armtrack.device.profiles.MagSpec`;
    True needs a MagSpec.
    """
    if not isinstance(spec, SensorSpec):
        raise ArmtrackError(f"draw_errors needs a SensorSpec, got {type(spec).__name__}")
    if magnetometer is None:
        magnetometer = isinstance(spec, MagSpec)
    if magnetometer and not isinstance(spec, MagSpec):
        raise ArmtrackError("magnetometer errors need a MagSpec (with hard_iron_sigma and "
                            "soft_iron_sigma)")
    bias = rng.normal(0.0, spec.bias_sigma, 3)
    matrix = np.eye(3) + np.diag(rng.normal(0.0, spec.scale_sigma, 3))
    off = ~np.eye(3, dtype=bool)
    matrix[off] += rng.normal(0.0, spec.misalignment_sigma, 6)
    if not magnetometer:
        return SensorErrors(bias, matrix)
    hard = rng.normal(0.0, spec.hard_iron_sigma, 3)
    iu = np.triu_indices(3)
    e = np.zeros((3, 3))
    e[iu] = rng.normal(0.0, spec.soft_iron_sigma, 6)
    e = e + np.triu(e, 1).T
    soft = np.eye(3) + e
    w, v = np.linalg.eigh(soft)
    if w.min() < SOFT_IRON_MIN_EIGENVALUE:
        soft = (v * np.maximum(w, SOFT_IRON_MIN_EIGENVALUE)) @ v.T
    soft = 0.5 * (soft + soft.T)
    return SensorErrors(bias, matrix, hard, soft)


def _spacings(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """(n,) the spacing before each sample (after it for the first), seconds."""
    n = len(t)
    if n == 0:
        return np.empty(0)
    if n == 1:
        return np.array([1.0 / rate_hz])
    d = np.diff(t)
    if not np.all(d > 0):
        raise ArmtrackError("sample times must be strictly increasing "
                            f"({int(np.count_nonzero(d <= 0))} steps are not)")
    return np.concatenate([d[:1], d])


def quantize(values: np.ndarray, spec: SensorSpec) -> np.ndarray:
    """Round to the nearest level of the spec's two's-complement ADC (see module docstring)."""
    lsb = spec.lsb
    half = 2.0 ** (spec.bits - 1)
    return np.clip(np.round(np.asarray(values, np.float64) / lsb), -half, half - 1.0) * lsb


def measure(true: np.ndarray, t_s: np.ndarray, spec: SensorSpec, errors: SensorErrors,
            rng: np.random.Generator | None, *, noise: bool = True) -> Measurement:
    """What the sensor reports for the true signal ``true`` (n, 3, SI) at times ``t_s`` (n,, s).

    Applies the errors (soft and hard iron first for a magnetometer), the bias random walk
    (when ``spec.bias_random_walk > 0``), white noise (when ``noise`` and
    ``spec.noise_density > 0``), clipping at +-range and quantization; see the module
    docstring for the formulas. ``noise=False`` turns off the white noise only: set
    ``bias_random_walk`` to 0 (``dataclasses.replace``) for a drift-free measurement. ``rng``
    may be None when nothing random is drawn. The random walk is drawn before the white
    noise.
    """
    x = np.asarray(true, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ArmtrackError(f"the true signal must have shape (n, 3), got {x.shape}")
    if t.shape != (len(x),):
        raise ArmtrackError(f"the sample times must have shape ({len(x)},), got {t.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(t))):
        raise ArmtrackError("the true signal and the sample times must be finite")
    n = len(x)
    dt = _spacings(t, spec.rate_hz)

    gain, offset = errors.linear()
    v = x @ gain.T + offset

    drift = np.zeros((n, 3))
    if spec.bias_random_walk > 0 and n > 1:
        if rng is None:
            raise ArmtrackError("measure needs a random generator for the bias random walk")
        steps = rng.standard_normal((n - 1, 3)) * (spec.bias_random_walk * np.sqrt(dt[1:]))[:, None]
        np.cumsum(steps, axis=0, out=drift[1:])
    v += drift

    if noise and spec.noise_density > 0 and n:
        if rng is None:
            raise ArmtrackError("measure needs a random generator for the white noise")
        v += rng.standard_normal((n, 3)) * (spec.noise_density / np.sqrt(dt))[:, None]

    saturated = np.any(np.abs(v) > spec.range, axis=1)
    values = quantize(np.clip(v, -spec.range, spec.range), spec)
    return Measurement(values=values, saturated=saturated, bias_drift=drift)


def calibration_truth(errors: SensorErrors) -> dict:
    """The correction that undoes the unit's linear errors, as JSON-ready lists.

    Gyroscope/accelerometer: ``{"bias": [3] SI, "matrix": 3x3}``, meaning
    ``calibrated = matrix @ (raw - bias)``, with ``bias = errors.bias`` and
    ``matrix = inv(errors.matrix)``.

    Magnetometer: ``{"hard_iron": [3] T, "soft_iron": 3x3}``, meaning
    ``calibrated = soft_iron @ (raw - hard_iron)``, with
    ``hard_iron = errors.matrix @ errors.hard_iron + errors.bias`` and
    ``soft_iron = inv(errors.matrix @ errors.soft_iron)`` (the combined inverse; it is not
    symmetric in general).
    """
    gain, offset = errors.linear()
    try:
        inverse = np.linalg.inv(gain)
    except np.linalg.LinAlgError:
        raise ArmtrackError("the sensor's error matrix is singular: no calibration undoes it") from None
    if errors.magnetometer:
        return {"hard_iron": offset.tolist(), "soft_iron": inverse.tolist()}
    return {"bias": offset.tolist(), "matrix": inverse.tolist()}


def dropouts(t_s: np.ndarray, rate_per_s: float, mean_len_s: float,
             rng: np.random.Generator) -> np.ndarray:
    """(n,) bool mask of samples lost in dropout bursts (True = lost).

    Bursts start as a Poisson process of ``rate_per_s`` over [t[0], t[-1]] and last an
    exponentially distributed time of mean ``mean_len_s``; a sample at time t is lost when
    ``start <= t < start + length`` for some burst. Takes the sample times (not a count) so
    irregular timing works.
    """
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1:
        raise ArmtrackError(f"the sample times must be one-dimensional, got shape {t.shape}")
    if rate_per_s < 0 or mean_len_s < 0:
        raise ArmtrackError("dropout rate and mean length must be >= 0")
    n = len(t)
    mask = np.zeros(n, dtype=bool)
    if n == 0 or rate_per_s == 0 or mean_len_s == 0:
        return mask
    span = float(t[-1] - t[0])
    k = rng.poisson(rate_per_s * span)
    if k == 0:
        return mask
    starts = t[0] + rng.uniform(0.0, span, k)
    ends = starts + rng.exponential(mean_len_s, k)
    lo = np.searchsorted(t, starts, side="left")
    hi = np.searchsorted(t, ends, side="left")
    edges = np.zeros(n + 1, dtype=np.int64)
    np.add.at(edges, lo, 1)
    np.add.at(edges, hi, -1)
    return np.cumsum(edges[:-1]) > 0


def jitter(t_s: np.ndarray, sigma_s: float, rng: np.random.Generator) -> np.ndarray:
    """Sample times with Gaussian timing jitter of ``sigma_s`` seconds added.

    Each offset is clipped to +-0.49 of the smallest spacing, so the order of the samples
    never changes (a truncated Gaussian when ``sigma_s`` is comparable to the spacing).
    """
    t = np.asarray(t_s, dtype=np.float64)
    if sigma_s < 0:
        raise ArmtrackError("jitter sigma must be >= 0")
    if sigma_s == 0 or len(t) == 0:
        return t.copy()
    e = rng.normal(0.0, sigma_s, t.shape)
    if len(t) > 1:
        limit = 0.49 * float(np.min(np.diff(t)))
        if limit <= 0:
            raise ArmtrackError("sample times must be strictly increasing")
        e = np.clip(e, -limit, limit)
    return t + e
