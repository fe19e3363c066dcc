"""Hand-held translation with exact truth: a single IMU carried through large linear
accelerations while it turns a little, as BROAD's "fast translation" trials (15-20).

The arm simulator's sensors move with the arm's joints; a hand-held sensor's position is free, so
these cases are made here: a rest (REST_S, the gyro's bias learned as on BROAD), then MOVE_S of
motion, then a rest. Position: a sum of sines per world axis (AMPLITUDE_M at 0.5-2 Hz,
random phases), faded in and out; BROAD trial 15's |a| - g is about 10 m/s^2 RMS in motion, and
these reach 5-12 m/s^2 RMS. Attitude: a fixed random start turned by a rotation vector of sines
(TURN_DEG at 0.1-0.6 Hz). The modern profile's sensors (``draw_errors``, ``measure``), the
accelerometer and magnetometer corrected with the true calibration, the gyro raw, as in
bench_sim_classes.py.

Two fields: ``homogeneous`` (the environment's), and ``gradient``: the field changes with the
position by GRADIENT_T_PER_M (a random direction of the gradient tensor's entries, symmetric and
traceless as a source-free field's is) and the motion is centred LIFT_M above the rest position,
as a sensor picked up from a table into a room's field (BROAD trial 15: 41.8 uT at rest, 45 uT
and a heading 3-4 deg off in motion).
"""

from __future__ import annotations

import numpy as np

from armtrack.quaternion import (matrix_from_quaternion, quaternion_from_rotation_vector, quaternion_multiply,
                                 quaternion_normalize, quaternion_conjugate)
from armtrack.simulation.room_field import field_change, gradient_tensor
from armtrack.units import MICROTESLA

RATE_HZ = 285.714
REST_S = 10.0  # s still before and after
MOVE_S = 50.0  # s of motion
FADE_S = 1.0  # s: the motion fades in and out
AMPLITUDE_M = 0.1  # m per sine (three per axis)
TURN_DEG = 15.0  # deg per sine (two per axis)
GRADIENT_T_PER_M = 10e-6  # T/m: the field's gradient in the ``gradient`` cases
LIFT_M = 0.3  # m: the motion's centre above the rest position
FIELDS = ("homogeneous", "gradient")


def _envelope(t: np.ndarray) -> np.ndarray:
    u = np.clip(np.minimum(t - REST_S, REST_S + MOVE_S - t) / FADE_S, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _sines(t: np.ndarray, rng, n: int, amp: float, f_lo: float, f_hi: float) -> np.ndarray:
    f = rng.uniform(f_lo, f_hi, (3, n))
    ph = rng.uniform(0, 2 * np.pi, (3, n))
    return amp * np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]).sum(axis=2)


def translation_truth(field: str, seed: int, rng: np.random.Generator | None = None) -> dict:
    """The exact truth of one case: times t (n,) s, position p (n, 3) m and attitude q (n, 4)
    q_W<-S, and what ideal sensors read: rate w (n, 3) rad/s, specific force f (n, 3) m/s^2,
    field m (n, 3) T, all in the sensor frame; acc_world (n, 3) m/s^2 the acceleration."""
    from armtrack.simulation.simulator import Environment

    rng = np.random.default_rng([seed, FIELDS.index(field)]) if rng is None else rng
    t = np.arange(int((2 * REST_S + MOVE_S) * RATE_HZ)) / RATE_HZ
    env = Environment()
    h = 0.1e-3  # s: central differences of the analytic paths
    pos_rng, rot_rng = rng.spawn(2)
    pos_state, rot_state = pos_rng.bit_generator.state, rot_rng.bit_generator.state

    def position(tt):
        pos_rng.bit_generator.state = pos_state
        lift = LIFT_M * _envelope(tt)[:, None] * np.array([0.0, 0.0, 1.0])
        return lift + _envelope(tt)[:, None] * _sines(tt, pos_rng, 3, AMPLITUDE_M, 0.5, 2.0)

    def attitude(tt):
        rot_rng.bit_generator.state = rot_state
        q0 = quaternion_normalize(rot_rng.normal(size=4))
        rv = np.radians(TURN_DEG) * _envelope(tt)[:, None] * _sines(tt, rot_rng, 2, 1.0, 0.1, 0.6)
        return quaternion_multiply(np.broadcast_to(q0, (len(tt), 4)), quaternion_from_rotation_vector(rv))

    p = position(t)
    acc_w = (position(t + h) - 2 * p + position(t - h)) / h**2
    q = attitude(t)
    dq = (attitude(t + h) - attitude(t - h)) / (2 * h)
    w_s = 2 * quaternion_multiply(quaternion_conjugate(q), dq)[:, 1:]  # body rate: 2 q* dq/dt
    r = matrix_from_quaternion(q)  # R_W<-S
    f_s = np.einsum("nji,nj->ni", r, acc_w - env.g_world)
    b_w = np.broadcast_to(env.m_world, p.shape).copy()
    if field == "gradient":
        b_w = b_w + field_change(gradient_tensor(GRADIENT_T_PER_M, rng), p, np.zeros(3))
    m_s = np.einsum("nji,nj->ni", r, b_w)
    return {"t": t, "p": p, "q": q, "w": w_s, "f": f_s, "m": m_s, "acc_world": acc_w}


def translation_case(field: str, seed: int) -> dict:
    """One case in bench_broad's trial form (mag in uT); ``movement`` marks the motion."""
    from armtrack.device import profiles
    from armtrack.simulation import sensor_model as sm

    rng = np.random.default_rng([seed, FIELDS.index(field)])
    tru = translation_truth(field, seed, rng)
    t, q, w_s, f_s, m_s = tru["t"], tru["q"], tru["w"], tru["f"], tru["m"]
    dev = profiles.profile("modern")
    err_rng, noise_rng = rng.spawn(2)
    out = {}
    for name, spec, true in (("gyr", dev.gyro, w_s), ("acc", dev.accel, f_s), ("mag", dev.mag, m_s)):
        e = sm.draw_errors(spec, err_rng)
        v = sm.measure(true, t, spec, e, noise_rng).values
        cal = sm.calibration_truth(e)
        if name == "acc":
            v = (v - cal["bias"]) @ np.asarray(cal["matrix"]).T
        elif name == "mag":
            v = (v - cal["hard_iron"]) @ np.asarray(cal["soft_iron"]).T / MICROTESLA
        out[name] = np.ascontiguousarray(v)
    t_ns = np.rint(t * 1e9).astype(np.int64)
    return {"t_s": t, "t_ns": t_ns, "Ts": 1.0 / RATE_HZ, **out, "q_gt": q,
            "movement": (t >= REST_S) & (t <= REST_S + MOVE_S)}
