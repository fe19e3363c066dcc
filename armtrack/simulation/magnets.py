"""Magnets near the sensors, as in BROAD's magnet trials: magnets fixed in the room that the
sensors move past (the field changes with the sensor's position) and magnets stuck to a module
(a field fixed in the sensor's frame). Both are written into the field each magnetometer sees,
world frame, T (``/truth/<segment>/magnetic_disturbance``).

- Room magnets: point dipoles, B(r) = mu0/(4 pi) (3 r (m . r) / |r|^5 - m / |r|^3), r the
  sensor's position from the magnet's. Each is placed at 3-10 cm, in a random direction, from
  where one sensor (drawn) is at a random time, with a moment in a random direction scaled so
  that the strongest field either sensor meets over the recording (at its magnetometer samples)
  is 50-500 uT; a magnet that a sensor would pass within 1 cm of is placed again.
- Attached magnets: a stretch with a magnet stuck to one module: a field of 20-100 uT in a
  direction fixed in the sensor's frame, ramped in and out over 0.5 s (quintic) as the magnet
  comes and goes. BROAD's magnet at 1 cm (trial 32) moves the field's norm over 12.6-83.1 uT,
  against 40.7-49.8 uT undisturbed (trial 07).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.simulation.housing import unit_vectors
from armtrack.simulation.motion import _smoothstep
from armtrack.units import MICROTESLA, MU0_OVER_4PI

#: a room magnet: placed this far from a sensor's position, m; its strongest field at a sensor, T
MAGNET_DISTANCE_M = (0.03, 0.10)
MAGNET_PEAK_FIELD = (50 * MICROTESLA, 500 * MICROTESLA)
#: no sensor passes closer to a magnet than this, m (else the magnet is placed again, up to
#: MAGNET_PLACEMENTS times)
MAGNET_CLEARANCE_M = 0.01
MAGNET_PLACEMENTS = 20
#: an attached magnet: its field at the sensor, T; how long it stays (ATTACHED_MIN_S plus an
#: exponential time of mean ATTACHED_MEAN_S), s; its ramp in and out, s
ATTACHED_FIELD = (20 * MICROTESLA, 100 * MICROTESLA)
ATTACHED_MIN_S = 2.0
ATTACHED_MEAN_S = 10.0
ATTACHED_RAMP_S = 0.5


@dataclass(frozen=True)
class Dipole:
    """A magnet fixed in the room: position (3,), m, world; moment (3,), A m^2, world."""

    position: np.ndarray
    moment: np.ndarray

    def field(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) T, world, at the points (n, 3), m, world."""
        r = points - self.position
        d2 = np.einsum("ni,ni->n", r, r)[:, None]
        mr = (r @ self.moment)[:, None]
        return MU0_OVER_4PI * (3 * r * mr / d2**2.5 - self.moment / d2**1.5)


def room_magnets(rate_per_s: float, duration_s: float, t_s: np.ndarray, paths: dict[str, np.ndarray],
                 rng: np.random.Generator) -> list[Dipole]:
    """Poisson(rate_per_s * duration_s) magnets placed near the sensors' paths (segment -> (n, 3),
    m, world, at the times t_s (n,), s), each scaled to its peak field (above)."""
    segments = list(paths)
    magnets = []
    for _ in range(rng.poisson(rate_per_s * duration_s)):
        for _ in range(MAGNET_PLACEMENTS):
            seg = segments[rng.integers(len(segments))]
            near = paths[seg][min(np.searchsorted(t_s, rng.uniform(0.0, duration_s)), len(t_s) - 1)]
            position = near + rng.uniform(*MAGNET_DISTANCE_M) * unit_vectors(rng, 1)[0]
            unit = Dipole(position, unit_vectors(rng, 1)[0])
            peak_field = rng.uniform(*MAGNET_PEAK_FIELD)
            closest = min(float(np.linalg.norm(p - position, axis=1).min()) for p in paths.values())
            if closest >= MAGNET_CLEARANCE_M:
                break
        strongest = max(float(np.linalg.norm(unit.field(p), axis=1).max()) for p in paths.values())
        magnets.append(Dipole(position, unit.moment * peak_field / strongest))
    return magnets


@dataclass(frozen=True)
class AttachedMagnet:
    """A magnet stuck to one module from ``start`` for ``duration``, s (ramps included): its field
    (3,), T, in the sensor's frame."""

    start: float
    duration: float
    field: np.ndarray

    def sensor_field(self, t_s: np.ndarray) -> np.ndarray:
        """(n, 3) T, sensor frame, at times t_s (n,), s."""
        tau = np.asarray(t_s, float) - self.start
        ramp = min(ATTACHED_RAMP_S, self.duration / 2)
        on = _smoothstep(tau / ramp)[0] * _smoothstep((self.duration - tau) / ramp)[0]
        return on[:, None] * self.field


def attached_magnets(rate_per_s: float, duration_s: float, segments: tuple[str, ...],
                     rng: np.random.Generator) -> dict[str, list[AttachedMagnet]]:
    """Poisson stretches over [0, duration_s], each with a magnet on one module (drawn)."""
    n = rng.poisson(rate_per_s * duration_s)
    which = rng.integers(len(segments), size=n)
    starts = rng.uniform(0.0, duration_s, n)
    lengths = ATTACHED_MIN_S + rng.exponential(ATTACHED_MEAN_S, n)
    fields = rng.uniform(*ATTACHED_FIELD, n)[:, None] * unit_vectors(rng, n)
    out = {seg: [] for seg in segments}
    for k in np.argsort(starts):
        out[segments[which[k]]].append(AttachedMagnet(float(starts[k]), float(lengths[k]), fields[k]))
    return out
