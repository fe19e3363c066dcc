"""The simulator's exact signals, each against an independent computation."""

from __future__ import annotations

import numpy as np
import pytest

from armtrack.arm import ArmGeometry
from armtrack.simulation.motion import named_motion
from armtrack.quaternion import (
    quaternion_conjugate,
    quaternion_from_rotation_vector,
    quaternion_multiply,
    quaternion_rotate,
    rotation_angle,
)
from armtrack.simulation.simulator import Environment, arm_truth, epsilon, motion_for, sample_times

MOUNTED = ArmGeometry(upper_mount=(np.cos(0.15), np.sin(0.15), 0.0, 0.0),
                      forearm_mount=(np.cos(0.1), 0.0, 0.0, np.sin(0.1)))


@pytest.mark.parametrize("name", ["calibration+fast", "static+joint"])
def test_motion_derivatives_are_exact(name):
    m = named_motion(name, 20, np.random.default_rng(4))
    t = np.linspace(0.01, m.duration - 0.01, 20000)
    # the motions are twice continuously differentiable, not thrice (pieces join, and fades end,
    # with a jump of the third derivative): a central difference of the rate there errs by about
    # h times that jump (up to ~100 rad/s^3 in the joint motion's quick moves), so h is small
    h = 1e-6
    q, qd, qdd = m.evaluate(t)
    qp, qdp, _ = m.evaluate(t + h)
    qm, qdm, _ = m.evaluate(t - h)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, atol=1e-6)
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd, atol=1e-4)


@pytest.mark.parametrize("geometry", [ArmGeometry(), MOUNTED])
def test_integrated_gyro_reproduces_orientation(geometry):
    """Noise-free gyro integrated (midpoint exponential map at 2 kHz) vs the true attitude, 60 s."""
    m = motion_for("fast", 60, 1)
    rate = 2000.0
    t = sample_times(m.duration, rate)
    truth = arm_truth(m, t, geometry, Environment())
    for s in truth.sensors.values():
        w = s.angular_velocity
        # body rates: q_{k+1} = q_k (x) exp(w(t_k + h/2) h), w at the midpoint from the average
        # of the exact rates at both ends plus its second-order correction (coning ignored: h small)
        w_mid = 0.5 * (w[1:] + w[:-1])
        dq = quaternion_from_rotation_vector(w_mid / rate)
        q = np.empty_like(s.orientation)
        q[0] = s.orientation[0]
        for k in range(len(dq)):  # test-only reference integrator
            q[k + 1] = quaternion_multiply(q[k], dq[k])
        err = np.degrees(rotation_angle(quaternion_multiply(quaternion_conjugate(s.orientation), q)))
        assert err.max() < 0.01, err.max()


def test_accelerometer_at_rest_reads_g_up():
    m = motion_for("static", 5, 0)
    t = sample_times(5, 100)
    truth = arm_truth(m, t, MOUNTED, Environment())
    for s in truth.sensors.values():
        np.testing.assert_allclose(np.linalg.norm(s.specific_force, axis=1), 9.80665, rtol=1e-12)
        up = quaternion_rotate(s.orientation, s.specific_force)
        np.testing.assert_allclose(up, np.tile([0, 0, 9.80665], (len(t), 1)), atol=1e-9)
        np.testing.assert_allclose(s.angular_velocity, 0, atol=1e-15)


def test_specific_force_is_second_difference_of_position():
    m = motion_for("fast", 20, 2)
    rate = 1000.0
    t = sample_times(m.duration, rate)
    env = Environment()
    truth = arm_truth(m, t, MOUNTED, env)
    h = 1 / rate
    # where pieces join, the motion is C2 but its jerk jumps, so the second difference (not
    # the simulator) is only O(h) accurate there: leave those samples out
    joints = np.cumsum([p.duration for p in m.pieces])
    near = (np.abs(t[1:-1, None] / 1e9 - joints[None, :]) < 3 * h).any(axis=1)
    for s in truth.sensors.values():
        a_w = (s.position[2:] - 2 * s.position[1:-1] + s.position[:-2]) / h**2
        f_expected = quaternion_rotate(quaternion_conjugate(s.orientation[1:-1]), a_w - env.g_world)
        err = np.abs(f_expected - s.specific_force[1:-1])[~near].max()
        assert err < 2e-3, err  # m/s^2 (signals ~10 m/s^2); the difference is O(h^2) accurate


def test_magnetometer_is_world_field_in_sensor_frame():
    m = motion_for("slow", 10, 3)
    t = sample_times(m.duration, 100)
    env = Environment()
    s = arm_truth(m, t, MOUNTED, env).sensors["forearm"]
    np.testing.assert_allclose(quaternion_rotate(s.orientation, s.magnetic_field),
                               np.tile(env.m_world, (len(t), 1)), atol=1e-18)


def test_a_room_gradient_is_a_source_free_field_about_where_the_sensors_start():
    """What ideal magnetometers read, turned into the world, less the Earth's field, is an affine
    map of the sensors' positions: a symmetric, traceless G of the strength asked for, zero
    halfway between where the two sensors start; the other sensors read as without it."""
    from armtrack.simulation.simulator import SEGMENTS, SimulationSettings, simulate

    # "session" moves the sensors in all three directions (0.09-0.22 m RMS), so that the fit pins G
    st = dict(motion="session", duration_s=10, rate_hz=100, mag_rate_hz=100, profile="modern", seed=2,
              sensor_errors=False)
    plain, room = simulate(SimulationSettings(**st)), simulate(SimulationSettings(**st, field_gradient=10e-6))
    env = Environment()
    change, points = [], []
    for seg in SEGMENTS:
        truth, rec = room.truth.sensors[seg], room.recordings[seg]
        np.testing.assert_array_equal(rec.gyro, plain.recordings[seg].gyro)
        np.testing.assert_array_equal(rec.accel, plain.recordings[seg].accel)
        change.append(quaternion_rotate(truth.orientation, rec.mag) - env.m_world)
        points.append(truth.position)
    change, points = np.concatenate(change), np.concatenate(points)
    a = np.c_[points, np.ones(len(points))]
    fit, *_ = np.linalg.lstsq(a, change, rcond=None)
    grad, offset = fit[:3].T, fit[3]
    np.testing.assert_allclose(change, a @ fit, atol=0.2e-6)  # the magnetometer's 0.15 uT steps
    np.testing.assert_allclose(grad, grad.T, atol=0.05e-6)
    assert abs(np.trace(grad)) < 0.05e-6
    assert np.linalg.norm(grad, 2) == pytest.approx(10e-6, rel=0.02)
    start = np.mean([room.truth.sensors[seg].position[0] for seg in SEGMENTS], axis=0)
    np.testing.assert_allclose(start @ grad.T + offset, 0.0, atol=0.05e-6)
    assert np.abs(change).max() > 1e-6  # the sensors moved through it


def test_fast_reaches_the_papers_epsilon():
    m = motion_for("fast", 60, 1)
    t = sample_times(m.duration, 200)
    truth = arm_truth(m, t, ArmGeometry(), Environment())
    for name, s in truth.sensors.items():
        peak = np.abs(epsilon(s.specific_force)).max() / 9.80665
        assert peak >= 0.6, (name, peak)
        assert np.degrees(np.abs(s.angular_velocity)).max() < 300  # within the paper's gyro range


def test_elbow_and_wrist_lengths():
    m = motion_for("session", 60, 5)
    t = sample_times(m.duration, 50)
    g = ArmGeometry()
    truth = arm_truth(m, t, g, Environment())
    np.testing.assert_allclose(np.linalg.norm(truth.elbow, axis=1), g.upper_arm_length, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(truth.wrist - truth.elbow, axis=1), g.forearm_length, rtol=1e-12)
