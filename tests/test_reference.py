"""A mocap reference on its own clock and frames, aligned to the IMU (armtrack.reference).

The model: q_ref(t + tau) = A (x) q_W<-S(t) (x) B, A = q_M<-W, B = q_S<-B. Every random draw is
seeded. Measured when written (synthetic, 120 Hz reference with 0.1 deg noise and gaps, IMU
285.7 Hz): offset error +0.03 ms (tau +37.3 ms) and +0.05 ms (-54.2 ms), A 0.12 / 0.14 deg (the
estimate's residual mean error), B 0.03 / 0.04 deg; with 0.3 deg noise -0.03 ms, 0.14, 0.06 deg.
"""

from __future__ import annotations

import numpy as np
import pytest

from armtrack.arm import ArmGeometry
from armtrack.errors import ArmtrackError
from armtrack.metrics import evaluate_orientation
from armtrack.quaternion import (
    quaternion_conjugate,
    quaternion_from_rotation_vector,
    quaternion_multiply,
    rotation_angle,
)
from armtrack.reference import align_reference, reference_in_estimate_frame
from armtrack.simulation.simulator import Environment, arm_truth, motion_for

IMU_RATE_HZ = 285.7
REF_RATE_HZ = 120.0
IMU_STEP_S = 1 / IMU_RATE_HZ
#: the known constants: A = q_M<-W and B = q_S<-B, tens of degrees about mixed axes
MOCAP_FROM_WORLD = quaternion_from_rotation_vector(np.radians([20.0, -35.0, 50.0]))
SENSOR_FROM_MARKER = quaternion_from_rotation_vector(np.radians([-30.0, 15.0, 40.0]))
GYRO_BIAS = np.array([0.01, -0.02, 0.015])  # rad/s


def angle_deg(p, q) -> float:
    return float(np.degrees(rotation_angle(quaternion_multiply(p, quaternion_conjugate(q)))))


def to_mocap(q_world_sensor: np.ndarray) -> np.ndarray:
    """q_M<-B = A (x) q_W<-S (x) B."""
    return quaternion_multiply(quaternion_multiply(MOCAP_FROM_WORLD, q_world_sensor), SENSOR_FROM_MARKER)


def noisy(q: np.ndarray, sigma_deg: float, rng) -> np.ndarray:
    return quaternion_multiply(q, quaternion_from_rotation_vector(rng.normal(0, np.radians(sigma_deg), (len(q), 3))))


def with_gaps(t: np.ndarray, q: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """An optical reference's faults: a 0.5 s occlusion (NaN rows 1000..1059), 2 % single lost
    frames, a run of missing stamps, and a NaN stamp."""
    t, q = t.copy(), q.copy()
    q[1000:1060] = np.nan
    q[rng.random(len(q)) < 0.02] = np.nan
    t[500] = np.nan
    keep = np.ones(len(t), bool)
    keep[2000:2100] = False
    return t[keep], q[keep]


# --- synthetic: the exact arm truth at both clocks ----------------------------------------------


def arm_sensor(t_s: np.ndarray):
    """The forearm sensor's exact truth (orientation q_W<-S, rate rad/s) at times t_s (s) of one
    seeded 30 s fast motion: the same motion at any times, so the reference needs no interpolation."""
    motion = motion_for("fast", 30.0, 3)
    return arm_truth(motion, np.rint(t_s * 1e9).astype(np.int64), ArmGeometry(), Environment()).sensors["forearm"]


@pytest.fixture(scope="module")
def imu():
    """IMU at 285.7 Hz: gyro with bias and noise, and an imperfect estimate (slow world-frame
    errors of 2 deg, about zero mean) beside the truth."""
    rng = np.random.default_rng(11)
    t = np.arange(int(30.0 * IMU_RATE_HZ)) / IMU_RATE_HZ
    truth = arm_sensor(t)
    gyro = truth.angular_velocity + GYRO_BIAS + rng.normal(0, 0.005, truth.angular_velocity.shape)
    error = np.radians(2.0) * np.sin(2 * np.pi * t[:, None] * [0.11, 0.17, 0.07] + [0.3, 1.2, 2.0])
    q_est = quaternion_multiply(quaternion_from_rotation_vector(error), truth.orientation)
    return t, gyro, q_est, truth.orientation


def mocap(tau_s: float, seed: int, noise_deg: float = 0.1):
    """The reference at 120 Hz on the mocap clock (stamps s = t_imu + tau), noisy and gapped."""
    rng = np.random.default_rng(seed)
    s = np.arange(0.4, 29.6, 1 / REF_RATE_HZ) + 0.0013  # not on the IMU's grid
    q = noisy(to_mocap(arm_sensor(s - tau_s).orientation), noise_deg, rng)
    return with_gaps(s, q, rng)


@pytest.mark.parametrize("tau_s, seed", [(0.0373, 1), (-0.0542, 2)])
def test_synthetic_offset_world_and_body_are_recovered(imu, tau_s, seed):
    t, gyro, q_est, q_true = imu
    t_ref, q_ref = mocap(tau_s, seed)
    al = align_reference(t, gyro, q_est, t_ref, q_ref)

    assert al.determined and al.problems == (), al.problems
    assert abs(al.offset_s - tau_s) < 0.1 * IMU_STEP_S  # 0.35 ms; measured 0.03 / 0.05 ms
    assert angle_deg(al.mocap_from_world, MOCAP_FROM_WORLD) < 0.5  # measured 0.12 / 0.14 deg
    assert angle_deg(al.sensor_from_marker, SENSOR_FROM_MARKER) < 0.5  # measured 0.03 / 0.04 deg
    assert np.abs(al.gyro_bias_rad_s - GYRO_BIAS).max() < 0.003
    assert al.offset_correlation > 0.9 and al.rate_correlation > 0.9 and abs(al.rate_scale - 1) < 0.02
    # the spread is the estimate's own 2 deg error, which the mean does not remove
    assert 1.5 < al.world_spread_deg < 3.5
    assert al.mocap_from_world[0] >= 0 and al.sensor_from_marker[0] >= 0

    q_gt = reference_in_estimate_frame(al, t, t_ref, q_ref)
    assert q_gt.shape == (len(t), 4)
    # the occlusion (mocap 8.73 .. 9.23 s) is NaN at the IMU times that fall in it, as is the time
    # outside the reference
    in_gap = (t + al.offset_s > 0.4 + 1001 / REF_RATE_HZ) & (t + al.offset_s < 0.4 + 1058 / REF_RATE_HZ)
    assert np.isnan(q_gt[in_gap]).all() and np.isnan(q_gt[t + al.offset_s < 0.39]).all()
    have = np.isfinite(q_gt[:, 0])
    assert have.mean() > 0.8  # a lost frame is a gap too (1.5 median intervals): measured 0.89
    # the aligned reference is the truth, to its noise (0.1 deg) and the alignment
    errors = np.degrees(rotation_angle(quaternion_multiply(q_gt[have], quaternion_conjugate(q_true[have]))))
    assert np.sqrt(np.mean(errors**2)) < 0.3, np.sqrt(np.mean(errors**2))  # measured 0.20 deg

    t_ns = np.rint(t * 1e9).astype(np.int64)
    against_aligned = evaluate_orientation(t_ns, q_est, t_ns, q_gt)
    against_truth = evaluate_orientation(t_ns, q_est, t_ns, np.where(have[:, None], q_true, np.nan))
    assert against_aligned.n_samples == against_truth.n_samples
    for field in ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg"):
        assert getattr(against_aligned, field) == pytest.approx(getattr(against_truth, field), abs=0.05)


def test_noisier_reference_and_an_offset_outside_the_window(imu):
    """0.3 deg of reference noise still leaves tau within a tenth of a sample; a window too
    narrow for the offset says so instead of reporting its edge."""
    t, gyro, q_est, _ = imu
    t_ref, q_ref = mocap(0.0373, 3, noise_deg=0.3)
    al = align_reference(t, gyro, q_est, t_ref, q_ref)
    assert al.determined, al.problems
    assert abs(al.offset_s - 0.0373) < 0.15 * IMU_STEP_S
    assert angle_deg(al.sensor_from_marker, SENSOR_FROM_MARKER) < 0.5

    narrow = align_reference(t, gyro, q_est, t_ref, q_ref, max_offset_s=0.02)
    assert not narrow.offset_determined and narrow.offset_s == 0.0
    assert any("edge of the search window" in p and "widen max_offset_s" in p for p in narrow.problems)


def test_a_gyro_in_degrees_per_second_is_named(imu):
    t, gyro, q_est, _ = imu
    t_ref, q_ref = mocap(0.0373, 4)
    al = align_reference(t, np.degrees(gyro), q_est, t_ref, q_ref)
    assert al.offset_determined  # the correlation of the magnitudes ignores their scale
    assert not al.body_determined and not al.world_determined
    assert any("are both in rad/s" in p for p in al.problems), al.problems


# --- too little rotation ------------------------------------------------------------------------


def one_axis(t_s: np.ndarray, axis: np.ndarray, amplitude: float) -> tuple[np.ndarray, np.ndarray]:
    """The sensor turning back and forth about one sensor axis: q_W<-S = q0 (x) exp(theta axis),
    and its rate theta' axis (rad/s)."""
    f = np.array([0.23, 0.41, 0.67])
    theta = amplitude * np.sin(2 * np.pi * f * t_s[:, None] + [0.0, 1.0, 2.0]).sum(axis=1)
    rate = amplitude * (2 * np.pi * f * np.cos(2 * np.pi * f * t_s[:, None] + [0.0, 1.0, 2.0])).sum(axis=1)
    q0 = quaternion_from_rotation_vector(np.radians([30.0, 10.0, -60.0]))
    q = quaternion_multiply(q0, quaternion_from_rotation_vector(theta[:, None] * axis))
    return q, rate[:, None] * axis


@pytest.mark.parametrize("amplitude, reason", [(0.6, "about one axis only"), (0.0, "hardly turned")])
def test_too_little_rotation_leaves_the_body_rotation_undetermined(amplitude, reason):
    rng = np.random.default_rng(7)
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    t = np.arange(int(20 * IMU_RATE_HZ)) / IMU_RATE_HZ
    q, rate = one_axis(t, axis, amplitude)
    gyro = rate + GYRO_BIAS + rng.normal(0, 0.005, rate.shape)
    s = np.arange(0.5, 19.5, 1 / REF_RATE_HZ)
    q_ref = noisy(to_mocap(one_axis(s - 0.0373, axis, amplitude)[0]), 0.1, rng)

    al = align_reference(t, gyro, q, s, q_ref)
    assert not al.body_determined and not al.world_determined
    body = [p for p in al.problems if p.startswith("the body rotation cannot be determined")]
    assert len(body) == 1 and reason in body[0], al.problems
    assert any("only together with the body rotation" in p for p in al.problems)
    if amplitude:
        # the rate magnitude still varies: the offset is found all the same
        assert al.offset_determined and abs(al.offset_s - 0.0373) < 0.25 * IMU_STEP_S
        assert al.rate_rms_rad_s[0] > 1.0 and al.rate_rms_rad_s[1] < 0.05
        assert "sensor axis [+0.67, -0.33, +0.67]" in body[0]
    else:
        assert not al.offset_determined and al.offset_s == 0.0
        assert any("time offset cannot be determined" in p and "hardly varies" in p for p in al.problems)


# --- real data: the BROAD excerpt ---------------------------------------------------------------


@pytest.fixture(scope="module")
def broad():
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.fusion import FusionSettings, estimate_orientation
    from conftest import SAMPLE

    rec = read_mcap(SAMPLE, None)
    imu, mag = rec.topic("/forearm/imu"), rec.topic("/forearm/mag")
    truth, movement = rec.topic("/truth/forearm/orientation"), rec.topic("/truth/forearm/movement")
    t = imu.t / 1e9
    fused = estimate_orientation(t, imu["angular_velocity"], imu["linear_acceleration"], mag["magnetic_field"],
                                 settings=FusionSettings.free_imu())
    moving = np.interp(imu.t, movement.t, movement["data"].astype(float)) > 0.5
    return imu.t, imu["angular_velocity"], fused.q, truth.t, truth["quaternion"], moving


def test_broad_excerpt_transformed_by_known_constants(broad):
    """Real data, whose reference is already in the IMU's frames: moved onto a mocap clock and
    frames by known tau, A and B, they are recovered on top of what the excerpt itself holds.

    The excerpt itself (measured): its reference leads the gyro by 4.2 ms (t_ref = t_imu - 4.2 ms;
    the vector fit of the rates agrees, and the estimate's own error is least near -2.5 ms), B is
    0.12 deg, and A is 0.49 deg: the forward estimate's mean world-frame error, which A absorbs.
    """
    t_ns, gyro, q_est, ref_ns, q_truth, moving = broad
    t = t_ns / 1e9
    own = align_reference(t, gyro, q_est, ref_ns / 1e9, q_truth)
    assert own.determined, own.problems
    assert abs(own.offset_ms + 4.2) < 1.0
    assert own.sensor_from_marker_deg < 0.5
    assert own.mocap_from_world_deg < 1.0

    tau = 0.0373
    q_ref = to_mocap(q_truth)
    al = align_reference(t, gyro, q_est, ref_ns / 1e9 + tau, q_ref)
    assert al.determined, al.problems
    assert abs(al.offset_s - tau - own.offset_s) < 0.1e-3
    assert abs(al.offset_s - tau) < 2 * IMU_STEP_S  # the excerpt's own 4.2 ms included
    assert angle_deg(al.sensor_from_marker, quaternion_multiply(own.sensor_from_marker, SENSOR_FROM_MARKER)) < 0.05
    assert angle_deg(al.sensor_from_marker, SENSOR_FROM_MARKER) < 0.5
    assert angle_deg(al.mocap_from_world, quaternion_multiply(MOCAP_FROM_WORLD, own.mocap_from_world)) < 0.05
    assert angle_deg(al.mocap_from_world, MOCAP_FROM_WORLD) < 1.0

    q_gt = reference_in_estimate_frame(al, t, ref_ns / 1e9 + tau, q_ref)
    q_own = reference_in_estimate_frame(own, t, ref_ns / 1e9, q_truth)
    aligned = evaluate_orientation(t_ns, q_est, t_ns, q_gt, mask=moving)
    same = evaluate_orientation(t_ns, q_est, t_ns, q_own, mask=moving)
    original = evaluate_orientation(t_ns, q_est, ref_ns, q_truth, mask=moving[np.searchsorted(t_ns, ref_ns)])
    for field in ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg"):
        assert getattr(aligned, field) == pytest.approx(getattr(same, field), abs=0.01)
        # what the alignment removes from the excerpt's own figures (1.40 / 1.09 / 0.88 deg):
        # its 4.2 ms and the estimate's mean error (measured: 1.24 / 1.01 / 0.71 deg)
        assert getattr(original, field) - 0.25 < getattr(aligned, field) <= getattr(original, field)


# --- bad inputs ---------------------------------------------------------------------------------


def _good():
    rng = np.random.default_rng(5)
    t = np.arange(600) / 100.0
    q = quaternion_from_rotation_vector(rng.normal(0, 0.3, (600, 3)))
    return dict(t_imu_s=t, gyro=rng.normal(0, 1, (600, 3)), q_est=q, t_ref_s=t[::2] + 0.01, q_ref=q[::2])


@pytest.mark.parametrize("change, message", [
    (dict(gyro=np.zeros((600, 4))), "gyro must have shape (600, 3)"),
    (dict(q_est=np.zeros((599, 4))), "q_est must have shape (600, 4)"),
    (dict(q_ref=np.zeros((300, 3))), "q_ref must have shape (300, 4)"),
    (dict(t_imu_s=np.zeros((600, 1))), "t_imu_s must be one-dimensional"),
    (dict(t_imu_s=np.array(["0"] * 600)), "t_imu_s must be numeric"),
    (dict(t_imu_s=np.r_[np.arange(300), np.arange(300)] / 100.0), "t_imu_s must be strictly increasing"),
    (dict(t_imu_s=np.r_[np.nan, np.arange(1, 600) / 100.0]), "t_imu_s holds non-finite stamps"),
    (dict(t_imu_s=np.arange(600) * 10_000_000), "pass seconds"),
    (dict(t_ref_s=(np.arange(300) / 50.0)[::-1]), "t_ref_s (its rows with a finite stamp and quaternion) must be strictly increasing"),
    (dict(q_ref=np.full((300, 4), np.nan)), "the reference has 0 usable samples"),
    (dict(gyro=np.full((600, 3), np.nan)), "the gyro has fewer than 2 finite rows"),
    (dict(t_ref_s=np.arange(300) / 50.0 + 100.0), "fall inside the gyro's recording"),
    (dict(max_offset_s=-1.0), "max_offset_s must be a positive number"),
    (dict(min_rotation_rad_s=float("nan")), "min_rotation_rad_s must be a positive number"),
    (dict(max_gap_s=0.0), "max_gap_s must be a positive number of seconds"),
])
def test_bad_inputs_raise_armtrack_errors(change, message):
    args = {**_good(), **change}
    with pytest.raises(ArmtrackError) as info:
        align_reference(args.pop("t_imu_s"), args.pop("gyro"), args.pop("q_est"), args.pop("t_ref_s"),
                        args.pop("q_ref"), **args)
    assert message in str(info.value)


def test_reference_in_estimate_frame_checks_its_inputs(imu):
    t, gyro, q_est, _ = imu
    t_ref, q_ref = mocap(0.0373, 1)
    al = align_reference(t, gyro, q_est, t_ref, q_ref)
    with pytest.raises(ArmtrackError, match="q_ref must have shape"):
        reference_in_estimate_frame(al, t, t_ref, q_ref[:, :3])
    with pytest.raises(ArmtrackError, match="t_imu_s holds non-finite"):
        reference_in_estimate_frame(al, np.r_[t[:-1], np.nan], t_ref, q_ref)
    # times in any order are answered in that order
    order = np.random.default_rng(0).permutation(len(t))
    np.testing.assert_array_equal(reference_in_estimate_frame(al, t[order], t_ref, q_ref),
                                  reference_in_estimate_frame(al, t, t_ref, q_ref)[order])
