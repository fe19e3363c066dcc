"""Allan deviation of a sensor's rates: its noise over averaging times, and what is read off it.

Overlapping Allan deviation (IEEE Std 952), with the angle random walk (the -1/2 slope read at
tau = 1 s) and the bias instability (the minimum over 0.664) of each axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError


@dataclass(frozen=True)
class AllanDeviation:
    """tau (m,) s; adev (m, 3) rad/s; angle_random_walk (3,) rad/sqrt(s) (adev at tau = 1 s on
    the -1/2 slope); bias_instability (3,) rad/s (minimum adev / 0.664)."""

    tau: np.ndarray
    adev: np.ndarray
    angle_random_walk: np.ndarray
    bias_instability: np.ndarray


def allan_deviation(x: np.ndarray, dt: float, points: int = 40) -> AllanDeviation:
    """Overlapping Allan deviation of evenly sampled rates ``x`` (n, 3), sample time ``dt`` s."""
    x = np.asarray(x, float)
    n = len(x)
    if n < 100:
        raise ArmtrackError(f"Allan deviation needs a long still recording; got {n} samples")
    m = np.unique(np.logspace(0, np.log10((n - 1) // 3), points).astype(int))
    # theta: the integrated rate, one contiguous row per axis, so each tau is a few
    # streaming passes without temporaries: d = theta[2m:] - 2 theta[m:-m] + theta[:-2m]
    theta = np.zeros((3, n + 1))
    np.cumsum(x.T, axis=1, out=theta[:, 1:])
    theta *= dt
    adev = np.empty((len(m), 3))
    work = np.empty((3, n))
    for k, mk in enumerate(m.tolist()):
        length = n + 1 - 2 * mk
        d = work[:, :length]
        np.subtract(theta[:, 2 * mk:], theta[:, mk:-mk], out=d)
        d -= theta[:, mk:-mk]
        d += theta[:, :length]
        adev[k] = np.sqrt(np.einsum("ij,ij->i", d, d) / length / (2 * (mk * dt) ** 2))
    tau = m * dt
    # angle random walk: the -1/2 slope line through the short-tau points, read at tau = 1 s
    short = tau <= max(tau[min(3, len(tau) - 1)], 0.1)
    arw = np.exp(np.mean(np.log(adev[short]) + 0.5 * np.log(tau[short])[:, None], axis=0))
    return AllanDeviation(tau, adev, arw, adev.min(axis=0) / 0.664)
