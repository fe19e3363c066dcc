"""Hand-held translation with exact truth (bench/translation_cases.py, issue 26: BROAD's "fast
translation" trial 15, where the forward filter trails VQF).

The cases' truth is checked against itself (the rate integrates to the attitude, the specific
force is the acceleration less gravity), then each estimator keeps a floor on them. Measured
(docs/benchmarks.md, "Fast translation", `bench_sim_classes.py --set translation --seeds 8`),
median over seeds 1-4, total / inclination RMSE over the motion, deg:

- homogeneous field: forward 0.40 / 0.30, VQF 0.46 / 0.35: the translation's acceleration, 10-14
  m/s^2 RMS, costs the forward filter's tilt nothing against VQF's;
- a field that changes with the position (10 uT/m, the motion 0.3 m above the rest): forward 3.80,
  VQF 3.26, smoother 2.96, offlineVQF 3.42: the field's heading reads 3-5 deg off in motion, and
  the forward filter's heading takes it into the gyro's bias (0.06-0.11 deg/s from its rest value;
  VQF's moves by < 0.01). That is the known gap; the floors keep it from growing.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from armtrack.quaternion import (quaternion_conjugate, quaternion_from_rotation_vector, quaternion_multiply,
                                 quaternion_rotate, rotation_angle)
from armtrack.units import MICROTESLA, STANDARD_GRAVITY

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_broad import score  # noqa: E402
from translation_cases import FIELDS, REST_S, translation_case, translation_truth  # noqa: E402

SEEDS = (1, 2, 3, 4)
#: field -> forward total, forward inclination, smoother total floors, deg (about 20 % above the
#: medians measured: 0.40 / 0.30 / 0.43 homogeneous, 3.80 / 0.34 / 2.96 gradient)
FLOORS = {"homogeneous": (0.48, 0.36, 0.52), "gradient": (4.6, 0.41, 3.6)}


@pytest.mark.parametrize("field", FIELDS)
def test_the_truth_is_consistent(field):
    tru = translation_truth(field, 1)
    t, q, w = tru["t"], tru["q"], tru["w"]
    # the body rate integrates to the attitude (midpoint rule over each 3.5 ms step)
    mid = 0.5 * (w[1:] + w[:-1])
    step = quaternion_from_rotation_vector(mid * np.diff(t)[:, None])
    q_next = quaternion_multiply(q[:-1], step)
    assert np.degrees(rotation_angle(quaternion_multiply(quaternion_conjugate(q[1:]), q_next))).max() < 1e-3
    # the specific force is the acceleration less gravity; still at first, and large in motion
    f_w = quaternion_rotate(q, tru["f"])
    assert np.allclose(f_w - tru["acc_world"], [0.0, 0.0, STANDARD_GRAVITY], atol=1e-9)
    rest = t < REST_S - 1
    assert np.abs(tru["acc_world"][rest]).max() < 1e-6 and np.abs(w[rest]).max() < 1e-9
    moving = (t > REST_S + 5) & (t < REST_S + 45)
    assert np.sqrt(np.mean((np.linalg.norm(tru["f"][moving], axis=1) - STANDARD_GRAVITY) ** 2)) > 4.0
    # the field: the environment's at rest; in the gradient, off by microtesla in motion
    m_w = quaternion_rotate(q, tru["m"])
    dev = np.linalg.norm(m_w[moving] - m_w[0], axis=1)
    assert np.allclose(m_w[rest], m_w[0], atol=1e-15)
    assert (dev.max() < 1e-15) if field == "homogeneous" else (np.median(dev) > 1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("field", FIELDS)
def test_floor_on_hand_held_translation(field):
    from armtrack.fusion import FusionSettings, estimate_orientation

    fwd, smo = [], []
    for seed in SEEDS:
        c = translation_case(field, seed)
        args = (c["t_s"], c["gyr"], c["acc"], c["mag"] * MICROTESLA)  # the cases give uT
        fwd.append(score(estimate_orientation(*args, settings=FusionSettings.free_imu()).q, c))
        smo.append(score(estimate_orientation(*args, settings=FusionSettings.free_imu(), smoother=True).q, c))
    total, incl, smooth = FLOORS[field]
    assert np.median([r["total"] for r in fwd]) < total
    assert np.median([r["inclination"] for r in fwd]) < incl
    assert np.median([r["total"] for r in smo]) < smooth
