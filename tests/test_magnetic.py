"""The magnetometer before it steers the heading: delay, reference field, disturbances, rest, sampling."""

from __future__ import annotations

import numpy as np
import pytest

from armtrack.fusion import FusionSettings, estimate_orientation, magnetic
from armtrack.fusion.kernel import FLAG_MAG_GATED, FLAG_MAG_NEW_FIELD, FLAG_MAG_USED, FLAG_REST
from armtrack.quaternion import (quaternion_conjugate, quaternion_from_rotation_vector, quaternion_interpolate,
                                 quaternion_multiply, quaternion_rotate, rotation_angle)
from armtrack.simulation.simulator import SimulationSettings, simulate

DEG = np.pi / 180


def _ideal(motion, seconds, seed, rate=200.0, **kw):
    return simulate(SimulationSettings(motion=motion, duration_s=seconds, seed=seed, rate_hz=rate, mag_rate_hz=rate,
                                       sensor_errors=False, **kw))


def _delayed(t, values, delay):
    return np.stack([np.interp(t - delay, t, values[:, i]) for i in range(3)], axis=1)


def _err(q, q_true):
    return np.degrees(rotation_angle(quaternion_multiply(q, quaternion_conjugate(q_true))))


@pytest.mark.parametrize("delay_ms", [0.0, 6.0, 15.0])
def test_a_known_magnetometer_delay_is_recovered(delay_ms):
    sim = _ideal("fast", 30, seed=2)
    rec = sim.recordings["forearm"]
    t = rec.t_ns / 1e9
    mag = _delayed(t, rec.mag, delay_ms / 1e3)
    est = magnetic.estimate_delay(t, rec.gyro, mag)
    assert abs(est * 1e3 - delay_ms) < 1.0, est
    causal = magnetic.estimate_delay(t, rec.gyro, mag, causal=True)
    assert causal.shape == t.shape and causal[0] == 0.0  # nothing is known before the first turns
    assert abs(causal[-1] * 1e3 - delay_ms) < 1.0, causal[-1]  # from its first 5000 points
    # fed in blocks, as fuse feeds it, the estimate is the same to the bit
    rng = np.random.default_rng(4)
    cuts = np.sort(rng.choice(np.arange(1, len(t)), 40, replace=False))
    tracker = magnetic.DelayTracker(float(np.median(np.diff(t))))
    parts, lo = [], 0
    for hi in [*cuts.tolist(), len(t)]:
        a = max(0, lo - magnetic.DELAY_BEFORE)
        b = min(len(t), hi + magnetic.DELAY_AFTER)
        parts.append(tracker.delays(rec.gyro[a:b], mag[a:b], a, lo, hi,
                                    len(t) if b == len(t) and hi == len(t) else hi + magnetic.DELAY_AFTER))
        lo = hi
    assert np.array_equal(np.concatenate(parts), causal)


def test_missing_field_readings_leave_the_delay_estimate_alone():
    """A few NaN readings (dropped samples, marked unusable) among the field's: their points tell
    no lag and are left out; they used to make the residuals' scale NaN, and the delay 0."""
    sim = _ideal("fast", 30, seed=2)
    rec = sim.recordings["forearm"]
    t = rec.t_ns / 1e9
    mag = _delayed(t, rec.mag, 0.009)
    mag[np.random.default_rng(3).choice(len(t), 60, replace=False)] = np.nan
    assert abs(magnetic.estimate_delay(t, rec.gyro, mag) * 1e3 - 9.0) < 1.0
    assert abs(magnetic.estimate_delay(t, rec.gyro, mag, causal=True)[-1] * 1e3 - 9.0) < 1.0
    mag[:] = np.nan  # no field at all: no estimate
    assert magnetic.estimate_delay(t, rec.gyro, mag) == 0.0
    assert not np.any(magnetic.estimate_delay(t, rec.gyro, mag, causal=True))


def test_undoing_the_delay_restores_the_field():
    sim = _ideal("fast", 20, seed=3, rate=1000.0)
    truth = sim.truth.sensors["upper_arm"]  # exact, unquantized rates and field
    t = sim.truth.t_ns / 1e9
    late = _delayed(t, truth.magnetic_field, 0.012)
    fixed = magnetic.undelay(truth.angular_velocity, late, 0.012)
    inner = (t > 0.1) & (t < t[-1] - 0.1)
    before = np.linalg.norm(late - truth.magnetic_field, axis=1)[inner]
    after = np.linalg.norm(fixed - truth.magnetic_field, axis=1)[inner]
    assert np.sqrt(np.mean(after**2)) < 0.1 * np.sqrt(np.mean(before**2))


def test_the_reference_field_is_the_mode_not_the_mean():
    rng = np.random.default_rng(0)
    norm = np.r_[rng.normal(44.4, 0.4, 6000), rng.uniform(20, 70, 4000)]  # 40 % of it disturbed
    dip = np.r_[rng.normal(68.7, 0.5, 6000), rng.uniform(0, 90, 4000)] * DEG
    ref = magnetic.field_reference(norm, dip)
    assert abs(ref.norm - 44.4) < 0.2 and abs(ref.dip / DEG - 68.7) < 0.2


def test_disturbances_grow_from_both_ends_and_close_short_islands():
    t = np.arange(0, 60, 0.01)
    dev = np.zeros_like(t)
    dev += np.where((t > 10) & (t < 20), 0.02 + 0.3 * np.sin(np.pi * (t - 10) / 10), 0.0)  # a slow bump
    dev += np.where((t > 21) & (t < 22), 0.4, 0.0)  # a second disturbance 1 s after it
    dev += np.where((t > 40) & (t < 40.5), 0.1, 0.0)  # inside the band, never outside the gate: no disturbance
    bad = magnetic.disturbed(t, dev, np.zeros_like(t), norm_tol=0.15, dip_tol=0.17, band=0.5, margin_s=0.5,
                             island_s=2.0)
    edges = np.flatnonzero(np.diff(bad.astype(int)))
    assert len(edges) == 2  # one interval: the bump and the second disturbance, joined
    start, end = t[edges[0] + 1], t[edges[1]]
    # the bump is beyond half the gate from 10 + 10 asin(0.055 / 0.3) / pi = 10.59 s: grown to there, less the margin
    assert abs(start - (10 + 10 * np.arcsin(0.055 / 0.3) / np.pi - 0.5)) < 0.02
    assert abs(end - 22.5) < 0.02
    assert not bad[(t > 39) & (t < 42)].any()


def test_rest_is_detected_and_the_bias_read_there():
    sim = simulate(SimulationSettings(motion="static+slow+static", duration_s=10, seed=4, rate_hz=200, mag_rate_hz=200))
    rec = sim.recordings["upper_arm"]
    t = rec.t_ns / 1e9
    r = estimate_orientation(t, rec.gyro, rec.accel, rec.mag, settings=FusionSettings(gyro_sampling="instant"))
    rest = (r.flags & FLAG_REST) > 0
    still = (t > 1.5) & (t < 10)  # the first static piece, after the detector's 1.5 s
    assert rest[still].mean() > 0.95 and not rest[(t > 12) & (t < 18)].any()
    # at the end of the first rest the bias is the mean rate of the still samples, to within their noise
    k = np.flatnonzero(still)[-1]
    mean = rec.gyro[t < 10].mean(axis=0)
    noise = rec.gyro[t < 10].std(axis=0) / np.sqrt((t < 10).sum())
    assert np.all(np.abs(r.bias[k] - mean) < 6 * noise + 0.01 * DEG)


def test_a_magnet_carried_on_the_sensor_is_held_out_and_a_new_room_is_accepted():
    """A hard-iron offset that turns with the sensor never settles into a new field (its norm
    changes as the sensor turns); a new homogeneous field does, after new_field_s of turning."""
    sim = _ideal("slow", 90, seed=5, rate=100.0)
    rec = sim.recordings["upper_arm"]
    t = rec.t_ns / 1e9
    truth = sim.truth.sensors["upper_arm"].orientation
    mag = rec.mag.copy()
    carried = (t > 20) & (t < 40)
    mag[carried] += np.array([15e-6, -10e-6, 5e-6])  # sensor frame: it turns with the sensor
    room = t > 55
    b = np.linalg.norm(rec.mag[0])
    turn = quaternion_from_rotation_vector(np.array([0, 0, 40 * DEG]))  # the field turned by 40 deg in the world
    field_w = quaternion_rotate(truth, rec.mag)
    mag[room] = quaternion_rotate(quaternion_conjugate(truth[room]), quaternion_rotate(turn, field_w[room]) * 1.3)
    s = FusionSettings(gyro_sampling="instant", heading_sigma=5 * DEG, new_field_s=10.0, new_field_rate_deg_s=9.0)
    r = estimate_orientation(t, rec.gyro, rec.accel, mag, settings=s)
    used, gated = (r.flags & FLAG_MAG_USED) > 0, (r.flags & FLAG_MAG_GATED) > 0
    assert gated[carried].mean() > 0.95
    assert _err(r.q[carried], truth[carried]).max() < 3.0  # the gyro carries the heading through it
    accepted = np.flatnonzero((r.flags & FLAG_MAG_NEW_FIELD) > 0)
    assert len(accepted) >= 1 and 65 <= t[accepted[0]] <= 80, t[accepted]
    assert used[t > t[accepted[0]] + 1].mean() > 0.95
    assert b > 0


def test_a_magnet_on_the_sensor_at_the_start_gives_way_to_the_rooms_field():
    """The first samples' field is the filter's reference, and nothing vouches for it: here a
    magnet rides on the sensor for the first 6 s, in a room whose field changes by 5 uT/m. Once
    it is gone, the room's field is taken as new after new_field_first_s (5 s) of turning, not
    new_field_s (20 s), and samples that stray into the old reference's gates as the sensor moves
    through the room do not restart it (before: taken at 26.0 s, the heading 14 deg off over
    20-40 s). The turn asked is in proportion to those 5 s (with a whole turn asked of them, as
    of 20 s: taken at 14.3 s)."""
    sim = simulate(SimulationSettings(motion="joint", duration_s=40, seed=5, rate_hz=100, mag_rate_hz=100,
                                      sensor_errors=False, field_gradient=5e-6))
    rec = sim.recordings["upper_arm"]
    t = rec.t_ns / 1e9
    truth = sim.truth.sensors["upper_arm"].orientation
    mag = rec.mag.copy()
    mag[t < 6] += np.array([15e-6, -10e-6, 5e-6])  # sensor frame: it turns with the sensor
    s = FusionSettings(gyro_sampling="instant", heading_sigma=5 * DEG)
    r = estimate_orientation(t, rec.gyro, rec.accel, mag, settings=s)
    accepted = t[(r.flags & FLAG_MAG_NEW_FIELD) > 0]
    dt = 0.01  # the candidate's first sample counts a step
    assert len(accepted) >= 1 and 6 + s.new_field_first_s - dt - 1e-9 <= accepted[0] <= 12, accepted
    late = t >= 20
    assert np.sqrt(np.mean(_err(r.q[late], truth[late]) ** 2)) < 5.0
    assert ((r.flags & FLAG_MAG_USED) > 0)[late].mean() > 0.95


@pytest.mark.parametrize("settings", ["arm", "free_imu"])
def test_a_field_no_earth_can_have_is_never_the_reference(settings):
    """The first 8 s next to a magnet: a field of 3.9x the Earth's, steady in the world, that
    passes every test a new homogeneous field does. Where the unit is known (``earth_field``,
    T, as in ``fuse``) it never steers the heading; once the sensor leaves it the Earth's field is
    taken as new, and the heading, which nothing told until then, is set from it at once (its
    variance that of an unknown heading, the correction as a whole rotation). Without the unit,
    the magnet's field is the reference and the heading stays off (measured 110 deg at 20-25 s;
    with the unit 0.9 and 2.4 deg)."""
    from dataclasses import replace

    from armtrack.fusion.settings import EARTH_FIELD_T

    sim = _ideal("joint", 40, seed=5, rate=100.0)
    rec = sim.recordings["upper_arm"]
    t = rec.t_ns / 1e9
    truth = sim.truth.sensors["upper_arm"].orientation
    mag = rec.mag.copy()
    near = t < 8
    magnet = np.broadcast_to(np.array([150e-6, -80e-6, 60e-6]), (near.sum(), 3))  # world frame
    mag[near] += quaternion_rotate(quaternion_conjugate(truth[near]), magnet)
    base = FusionSettings(gyro_sampling="instant") if settings == "arm" else FusionSettings.free_imu()
    after = (t >= 20) & (t < 25)
    errors = {}
    for known in (False, True):
        s = replace(base, gyro_sampling="instant", earth_field=EARTH_FIELD_T if known else None)
        r = estimate_orientation(t, rec.gyro, rec.accel, mag, settings=s)
        errors[known] = np.sqrt(np.mean(_err(r.q[after], truth[after]) ** 2))
        if known:
            assert not ((r.flags & FLAG_MAG_USED) > 0)[near].any()
            accepted = t[(r.flags & FLAG_MAG_NEW_FIELD) > 0]
            dt = 0.01  # the candidate's first sample counts a step
            assert len(accepted) == 1 and 8 + s.new_field_first_s - dt - 1e-9 <= accepted[0] < 20, accepted
    assert errors[True] < 3.5 and errors[False] > 30, errors


@pytest.mark.parametrize("bad", [(100e-6, 15e-6), (-1e-6, 50e-6), (float("nan"), 1.0)])
def test_an_earth_field_range_that_is_none_is_refused(bad):
    from armtrack.errors import ArmtrackError

    with pytest.raises(ArmtrackError, match="earth_field must be"):
        FusionSettings(earth_field=bad)


def test_digital_gyro_samples_are_integrated_as_period_means():
    """Samples that are the mean rate over the period before them (a digital gyro's): the
    'average' strapdown is exact for them, the instantaneous three-sample method lags."""
    sim = _ideal("fast", 20, seed=6, rate=1000.0)
    truth = sim.truth.sensors["forearm"]
    t_all = sim.truth.t_ns / 1e9
    q_all = truth.orientation
    keep = np.arange(0, len(t_all), 10)  # 100 Hz from 1 kHz
    t = t_all[keep]
    # the mean rate over (t_{k-1}, t_k]: the rotation between the attitudes, over the interval
    d = quaternion_multiply(quaternion_conjugate(q_all[keep][:-1]), q_all[keep][1:])
    from armtrack.quaternion import rotation_vector_from_quaternion

    w = np.vstack([truth.angular_velocity[:1], rotation_vector_from_quaternion(d) / np.diff(t)[:, None]])
    q0 = q_all[0]
    from armtrack.fusion.strapdown import rotation_increments

    errors = {}
    for method in ("average", "three_sample"):
        phi = rotation_increments(t, w, method)
        q = np.empty((len(t), 4))
        q[0] = q0
        dq = quaternion_from_rotation_vector(phi)
        for k in range(len(phi)):
            q[k + 1] = quaternion_multiply(q[k], dq[k])
        errors[method] = _err(q, q_all[keep]).max()
    assert errors["average"] < 0.05 and errors["three_sample"] > 5 * errors["average"], errors


def test_the_arm_holds_its_figures_through_magnetic_disturbances():
    """Simulated fast arm motion with 20 uT disturbances about every 10 s, compensated: the
    forward filter and the smoother within issue 4's targets (1.0 deg upper arm, 1.5 forearm)."""
    from armtrack.arm import ArmGeometry
    from armtrack.fusion import SegmentInput, fuse_arm

    sim = simulate(SimulationSettings(motion="fast", duration_s=40, seed=1, disturbance_rate_per_s=0.1,
                                      sensor_errors=False, rate_hz=100, mag_rate_hz=100))
    assert np.linalg.norm(sim.disturbance, axis=1).max() > 15e-6
    inputs = {seg: SegmentInput(r.t_ns / 1e9, r.gyro, r.accel, r.mag) for seg, r in sim.recordings.items()}
    s = FusionSettings(gyro_sampling="instant")
    for smoother in (False, True):
        up, fo = fuse_arm(inputs["upper_arm"], inputs["forearm"], sim.settings.geometry or ArmGeometry(), s,
                          smoother=smoother)
        for seg, out, limit in (("upper_arm", up, 1.0), ("forearm", fo, 1.5)):
            truth = sim.truth.sensors[seg].orientation
            e = _err(out.result.q, quaternion_interpolate(inputs[seg].t_s, sim.truth.t_ns / 1e9, truth))
            assert np.sqrt(np.mean(e**2)) < limit, (seg, smoother, np.sqrt(np.mean(e**2)))


# --- does the field look calibrated? (armtrack.calibration.field_check) ---------------------------------


def _turned_field(n, seed, cap_deg=180.0, field=50e-6, noise=0.3e-6):
    """A homogeneous field seen from a sensor turned through directions within cap_deg of one axis:
    (n, 3) T in the sensor frame, noisy."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(np.cos(np.radians(cap_deg)), 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    r = np.sqrt(1 - z * z)
    return field * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1) + rng.normal(0, noise, (n, 3))


def test_a_hard_and_soft_iron_is_found_and_a_clean_field_is_kept():
    from armtrack.calibration.field_check import judge_field

    clean = _turned_field(20_000, seed=1)
    j = judge_field(clean)
    assert j.verdict == "calibrated", j
    hard = np.array([12e-6, -8e-6, 5e-6])
    soft = np.array([[1.08, 0.02, 0.0], [0.02, 0.95, 0.01], [0.0, 0.01, 1.0]])
    j = judge_field(clean @ soft.T + hard)
    assert j.verdict == "uncalibrated" and j.model == "ellipsoid", j
    np.testing.assert_allclose(j.hard_iron, hard, atol=0.3e-6)
    # the fit undoes the distortion: the corrected field is the clean one, up to scale
    corrected = j.corrected(clean @ soft.T + hard)
    cos = np.einsum("ij,ij->i", corrected, clean) / np.linalg.norm(corrected, axis=1) / np.linalg.norm(clean, axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 2.0
    assert j.norm_range[0] < 40e-6 and j.norm_range[1] > 60e-6  # the norm follows the orientation


def test_a_cap_of_directions_cannot_be_checked_and_a_disturbance_is_no_iron():
    from armtrack.calibration.field_check import judge_field

    j = judge_field(_turned_field(5000, seed=2, cap_deg=15.0) + [20e-6, 0, 0])  # a hard iron, turned too little
    assert j.verdict == "unchecked" and j.coverage < 0.15, j
    # a calibrated sensor that passes steel a fifth of the time: the field changes, not with the orientation
    m = _turned_field(20_000, seed=3)
    m[4000:8000] += np.linspace(0, 1, 4000)[:, None] * [15e-6, 10e-6, -5e-6]
    assert judge_field(m).verdict == "calibrated"
    # and an uncalibrated one that does: found all the same
    assert judge_field(m + [10e-6, 6e-6, -4e-6]).verdict == "uncalibrated"


def test_the_heading_error_of_a_hard_iron_across_the_field():
    """Level sensor, field north with dip 60 deg (horizontal part 25 uT), hard iron 25 uT along the
    sensor's x axis: with x east the compass reads 45 deg off, with x north (along the field) right."""
    from armtrack.calibration.field_check import FieldJudgement, heading_errors

    fit = FieldJudgement("uncalibrated", 2, 1.0, (0.0, 0.0), 0.0, "sphere", np.array([25e-6, 0, 0]), np.eye(3), 50e-6,
                         0.0, 0.0)
    b = 50e-6 * np.array([0.0, np.cos(np.radians(60)), -np.sin(np.radians(60))])  # world: ENU, north, down
    up = np.array([[0.0, 0, 1], [0.0, 0, 1]])
    x_east = b  # sensor axes = world axes
    x_north = np.array([b[1], 0.0, b[2]])  # turned 90 deg about up: x north, y west
    read = np.stack([x_east, x_north]) + fit.hard_iron
    e = np.degrees(heading_errors(read, up, fit))
    assert abs(abs(e[0]) - 45.0) < 1e-9 and abs(e[1]) < 1e-9


def test_the_field_norms_histogram_is_numpys_at_every_edge():
    """The reference field's bins, found from each norm's logarithm (numpy sorts the values for
    bins of unequal width), count as np.histogram does: values on an edge, a hair either side of
    it, at both ends, and outside."""
    rng = np.random.default_rng(6)
    for median in (41.8, 4.18e-5, 0.43):  # uT, T, gauss
        edges = median * np.exp(np.arange(-0.6, 0.6, 0.005))
        on = np.r_[edges, np.nextafter(edges, 0), np.nextafter(edges, np.inf)]
        for v in (rng.normal(median, 0.05 * median, 20000), rng.normal(median, 0.7 * median, 5000), on, np.zeros(0)):
            assert np.array_equal(magnetic._histogram(v, edges), np.histogram(v, edges)[0])
