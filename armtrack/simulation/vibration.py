"""Vibration: stretches of sustained high-frequency shaking of one sensor module (a vibrating
phone or tool against the case, as in BROAD's vibration trials: about 43 Hz, 2-4 m/s^2 in 1 s
windows, below 1 deg/s).

Each stretch shakes the housing on its mount (:mod:`.housing`) at one frequency: a displacement
D w(tau) sin(omega tau + a) along a direction and a rotation Theta w(tau) sin(omega tau + b) about
an axis, both fixed in the sensor frame, w a quintic fade in and out (:class:`.motion.Piece`), so
that the acceleration peaks at about D omega^2 and the rate at about Theta omega. Real motion of
the sensor, so in the truth.
"""

from __future__ import annotations

import numpy as np

from armtrack.simulation.housing import Shake, unit_vectors
from armtrack.simulation.motion import Piece
from armtrack.units import DEG

#: the shaking's frequency, Hz, peak acceleration, m/s^2, and peak rate, rad/s
VIBRATION_HZ = (10.0, 45.0)
VIBRATION_ACC_MS2 = (1.0, 5.0)
VIBRATION_RATE = (0.5 * DEG, 5.0 * DEG)
#: a stretch lasts VIBRATION_MIN_S plus an exponential time of mean VIBRATION_MEAN_S, s, faded
#: in and out over VIBRATION_FADE_S
VIBRATION_MIN_S = 1.0
VIBRATION_MEAN_S = 5.0
VIBRATION_FADE_S = 0.2


def draw_vibration(rate_per_s: float, duration_s: float, segments: tuple[str, ...],
                   rng: np.random.Generator) -> dict[str, list[Shake]]:
    """Poisson stretches over [0, duration_s], rate_per_s in all, each on one sensor (drawn) and
    cut at the recording's end. segment -> its shakes."""
    n = rng.poisson(rate_per_s * duration_s)
    out = {seg: [] for seg in segments}
    which = rng.integers(len(segments), size=n)
    starts = rng.uniform(0.0, duration_s, n)
    lengths = VIBRATION_MIN_S + rng.exponential(VIBRATION_MEAN_S, n)
    axes, directions = unit_vectors(rng, n), unit_vectors(rng, n)
    hz = rng.uniform(*VIBRATION_HZ, n)
    acc, rate = rng.uniform(*VIBRATION_ACC_MS2, n), rng.uniform(*VIBRATION_RATE, n)
    phases = rng.uniform(0.0, 2 * np.pi, (n, 2))
    for k in np.argsort(starts):
        om = 2 * np.pi * hz[k]
        length = float(min(lengths[k], duration_s - starts[k]))
        if length <= 2 * VIBRATION_FADE_S:
            continue
        shape = Piece(length, np.zeros(2), np.zeros(2), np.array([[rate[k] / om, acc[k] / om**2]]),
                      np.full((1, 2), hz[k]), phases[k][None], VIBRATION_FADE_S)
        out[segments[which[k]]].append(Shake(float(starts[k]), axes[k], directions[k], shape))
    return out
