"""A room whose field changes with position: the steel in its walls, floor and furniture.

Indoors the field is not the Earth's alone: within a metre it changes by a few uT (BROAD's trial
15, Laidig et al. 2021: 41.8 uT where the sensor rests, about 45 uT and a heading 3-4 deg off 0.3
m away, about 10 uT/m). Over the metre an arm reaches, the field is taken as its first-order
Taylor expansion about a place x0:

    B(x) = B0 + G (x - x0)

G (3, 3), T/m, is the field's gradient. A field without currents or sources in the room is
curl-free and divergence-free, so G is symmetric and traceless: five numbers, drawn here in a
random direction of that space and scaled to a given strength (G's spectral norm, the largest
change of the field per metre in any direction).
"""

from __future__ import annotations

import numpy as np


def gradient_tensor(strength_t_per_m: float, rng: np.random.Generator) -> np.ndarray:
    """A random symmetric, traceless gradient (3, 3), T/m, of spectral norm ``strength_t_per_m``
    (0: zeros, with the same draw)."""
    a = rng.normal(size=(3, 3))
    grad = a + a.T
    grad -= np.trace(grad) / 3 * np.eye(3)
    return grad * (strength_t_per_m / np.linalg.norm(grad, 2))


def field_change(grad: np.ndarray, points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """G (x - x0) at the points (n, 3), m, world: (n, 3), T, world."""
    return (points - origin) @ grad.T
