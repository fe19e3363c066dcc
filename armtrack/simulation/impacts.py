"""Impacts: taps on a sensor module's case, as BROAD's tapping trials have them (spikes of up to
about 170 m/s^2 ringing for some 20 ms, the gyro jumping by 100-200 deg/s for a sample or two).

A tap jolts the housing on its mount and lets it ring (:mod:`.housing`): a displacement
x(tau) = D sin^4(pi tau / T) along a direction fixed in the sensor frame, whose acceleration
x'' = (4 pi^2 D / T^2) sin^2(3 cos^2 - sin^2) (of pi tau / T) is a spike of central lobe T/3 and
peak 4 pi^2 D / T^2 between two lobes of half its height, so that the housing comes back to rest
where it was (a few mm at most); and a rotation ringing about an axis fixed in the sensor frame,
theta(tau) = Theta sin^2(pi tau / L) sin(omega tau), whose rate peaks at about Theta omega (a
fraction of a degree: real motion, in the truth). Both start and end with zero rate and
acceleration. Times, sensors, directions and sizes are drawn from the seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.simulation.housing import Shake, unit_vectors
from armtrack.units import DEG

#: the spike's peak acceleration, m/s^2, and its central lobe, s (the whole pulse is 3 lobes long)
IMPACT_PEAK_MS2 = (20.0, 150.0)
IMPACT_LOBE_S = (0.002, 0.010)
#: the ringing: frequency, Hz, peak rate, rad/s, and length, s
IMPACT_RING_HZ = (60.0, 150.0)
IMPACT_RING_RATE = (30.0 * DEG, 200.0 * DEG)
IMPACT_RING_S = (0.02, 0.05)


@dataclass(frozen=True)
class ImpactPulse:
    """peak: the spike's peak acceleration, m/s^2; lobe: its central lobe, s; ring_hz, Hz,
    ring_rate, rad/s (the ringing's peak rate, within a few %), ring_s, s: the rotation's ringing."""

    peak: float
    lobe: float
    ring_hz: float
    ring_rate: float
    ring_s: float

    @property
    def duration(self) -> float:
        return max(3 * self.lobe, self.ring_s)

    def evaluate(self, tau: np.ndarray):
        tau = np.asarray(tau, float)
        q, qd, qdd = np.zeros((3, len(tau), 2))
        # the ringing: Theta sin^2(pi v) sin(omega tau), v = tau / L
        length, om = self.ring_s, 2 * np.pi * self.ring_hz
        theta = self.ring_rate / om
        inside = (tau >= 0) & (tau <= length)
        v, tt = tau[inside] / length, tau[inside]
        win, dwin, ddwin = (np.sin(np.pi * v) ** 2, np.pi / length * np.sin(2 * np.pi * v),
                            2 * (np.pi / length) ** 2 * np.cos(2 * np.pi * v))
        s, c = np.sin(om * tt), np.cos(om * tt)
        q[inside, 0] = theta * win * s
        qd[inside, 0] = theta * (dwin * s + win * om * c)
        qdd[inside, 0] = theta * (ddwin * s + 2 * dwin * om * c - win * om**2 * s)
        # the jolt: D sin^4(pi u), u = tau / T
        span = 3 * self.lobe
        k = np.pi / span
        d = self.peak / (4 * k**2)
        inside = (tau >= 0) & (tau <= span)
        sn, cs = np.sin(k * tau[inside]), np.cos(k * tau[inside])
        q[inside, 1] = d * sn**4
        qd[inside, 1] = d * 4 * k * sn**3 * cs
        qdd[inside, 1] = d * 4 * k**2 * sn**2 * (3 * cs**2 - sn**2)
        return q, qd, qdd


def draw_impacts(rate_per_s: float, duration_s: float, segments: tuple[str, ...],
                 rng: np.random.Generator) -> dict[str, list[Shake]]:
    """Poisson taps over [0, duration_s], rate_per_s in all; each on one sensor (drawn), at a
    time, direction, ringing axis and sizes uniform in the ranges above. segment -> its shakes."""
    n = rng.poisson(rate_per_s * duration_s)
    out = {seg: [] for seg in segments}
    which = rng.integers(len(segments), size=n)
    starts = rng.uniform(0.0, duration_s, n)
    axes, directions = unit_vectors(rng, n), unit_vectors(rng, n)
    sizes = [rng.uniform(lo, hi, n) for lo, hi in (IMPACT_PEAK_MS2, IMPACT_LOBE_S, IMPACT_RING_HZ,
                                                   IMPACT_RING_RATE, IMPACT_RING_S)]
    for k in np.argsort(starts):
        pulse = ImpactPulse(*(float(x[k]) for x in sizes))
        out[segments[which[k]]].append(Shake(float(starts[k]), axes[k], directions[k], pulse))
    return out
