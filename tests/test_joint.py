"""The joint from the motion alone: axes, the joint filter, the centre, the mounts, and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtrack.arm import ArmGeometry
from armtrack.errors import ArmtrackError, InsufficientMotionError
from armtrack.formats.mcap.reader import read_mcap
from armtrack.kinematics.joint_filter import (JointFilterSettings, JointModel, coefficients, initial_covariance,
                                             relative_orientation)
from armtrack.quaternion import (matrix_from_quaternion, quaternion_conjugate, quaternion_from_rotation_vector,
                                 quaternion_multiply, quaternion_normalize, rotation_angle)

DEG = np.pi / 180


def _run(runner, cli, *args, code=0):
    r = runner.invoke(cli, [str(a) for a in args])
    assert r.exit_code == code, r.output
    return r


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


@pytest.fixture(scope="module")
def chains(tmp_path_factory):
    """Two-sensor chains as a user records them: random mounts, no pose, no geometry, raw sensors
    (modern profile), the joint motion; fused as imported recordings are (each sensor on its own)."""
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    runner = CliRunner()
    d = tmp_path_factory.mktemp("chains")
    cases = {"hinge6": ("hinge", 21, ["--six-axis"]), "elbow6": ("elbow", 22, ["--six-axis"]),
             "elbow9": ("elbow", 23, ["--local-disturbances", "0.05"])}
    for name, (kind, seed, extra) in cases.items():
        _run(runner, cli, "simulate", "--motion", "joint", "--duration", "90", "--rate", "100", "--profile", "modern",
             "--seed", seed, "--joint", kind, "--mounts", "random", "--geometry", "unknown", *extra, "-q",
             "-o", d / f"{name}.mcap")
        _run(runner, cli, "fuse", d / f"{name}.mcap", "--compensation", "off", "-q", "-o", d / f"{name}_fused.mcap")
    # the nine-axis one calibrated (its true calibration), so that the fusion trusts its fields
    (d / "cal.json").write_bytes(read_mcap(d / "elbow9.mcap", []).attachment("truth_calibration.json").data)
    for name, mode in (("elbow9_cal", "auto"), ("elbow9_cal_nomag", "ignore")):
        _run(runner, cli, "fuse", d / "elbow9.mcap", "--cal", d / "cal.json", "--compensation", "off",
             "--magnetometer", mode, "-q", "-o", d / f"{name}_fused.mcap")
    return runner, cli, d


def _truth_geometry(path) -> ArmGeometry:
    return ArmGeometry.from_json(read_mcap(path, []).attachment("truth_arm.json").data.decode())


def _inputs(path):
    """The recording, and its joint inputs as one block (with whether each fusion took a field's
    heading, and whether the gyros average)."""
    from armtrack.pipeline.kinematics.joint import read_joint

    return read_mcap(path, None), *read_joint(str(path))


@pytest.mark.parametrize("name, kind, limit_deg", [("hinge6", "hinge", 1.5), ("elbow6", "elbow", 3.0)])
def test_axes_found_from_the_motion_with_random_mounts(chains, name, kind, limit_deg):
    from armtrack.kinematics.joint_axes import estimate_joint_axes

    _, _, d = chains
    _, x, _, _ = _inputs(d / f"{name}_fused.mcap")
    axes = estimate_joint_axes(x.t_s, x.q1, x.q2, x.w1, x.w2)
    g = _truth_geometry(d / f"{name}.mcap")
    m_u, m_f = matrix_from_quaternion(np.asarray(g.upper_mount)), matrix_from_quaternion(np.asarray(g.forearm_mount))
    assert axes.kind == kind  # decided from the motion
    # measured: hinge 0.4 / 0.3 deg, elbow 1.4 / 1.1 deg
    assert _angle_deg(axes.axis_upper, m_u[0]) < limit_deg
    assert _angle_deg(axes.axis_forearm, m_f[0] if kind == "hinge" else m_f[1]) < limit_deg
    if kind == "elbow":
        assert abs(np.degrees(np.arccos(axes.cos_alpha)) - 90) < 3
        assert np.degrees(axes.pronation_range) > 60


@pytest.mark.parametrize("name", ["hinge6", "elbow6"])
def test_pose_free_path_holds_the_heading_without_a_magnetometer(chains, name):
    runner, cli, d = chains
    r = _run(runner, cli, "kinematics", d / f"{name}_fused.mcap", "--align", "motion", "--elbow-constraint",
             "--arm-out", d / f"{name}_arm.json", "-o", d / f"{name}_kin.mcap")
    lines = r.stderr.splitlines()
    assert "alignment: motion (the joint's axes and centre, no pose)" in lines[0]
    assert lines[1].startswith(f"joint: {name[:5]} (")
    ev = json.loads(_run(runner, cli, "evaluate", d / f"{name}_kin.mcap", "--json").output)
    rel = ev["relative_orientation"]
    # six-axis filters alone: their relative heading is arbitrary; through the joint it is held
    # (measured: hinge 1.0, elbow 2.2 deg; each filter's own pair 50-110 deg)
    assert rel["/forearm/orientation"]["rmse_deg"] > 20
    assert rel["/forearm/orientation/constrained"]["rmse_deg"] < (2.0 if name == "hinge6" else 3.5)
    assert ev["joints"]["elbow_flexion"]["offset_free_rmse_deg"] < 2.0
    # the zero of flexion from the joint centre (the simulated sensors sit on the bone)
    assert abs(ev["joints"]["elbow_flexion"]["offset_deg"]) < 4.0
    # the mounts found, and where the sensors sit
    found, true = ArmGeometry.from_json((d / f"{name}_arm.json").read_text()), _truth_geometry(d / f"{name}.mcap")
    turn = lambda a, b: np.degrees(rotation_angle(quaternion_multiply(np.asarray(a), quaternion_conjugate(np.asarray(b)))))
    assert turn(found.upper_mount, true.upper_mount) < 4.0  # measured: hinge 0.5, elbow 3.6 deg
    if name == "hinge6":
        assert turn(found.forearm_mount, true.forearm_mount) < 4.0
    else:  # the zero of pronation is not in the motion (mid-range): only the pronation axis is
        m_found, m_true = (matrix_from_quaternion(np.asarray(m)) for m in (found.forearm_mount, true.forearm_mount))
        assert _angle_deg(m_found[1], m_true[1]) < 4.0
    assert np.linalg.norm(np.subtract(found.upper_sensor, true.upper_sensor)[1:]) < 0.03
    assert found.joint == name[:5] and found.flexion_axis is not None
    # the record of what was found travels in the file
    record = read_mcap(d / f"{name}_kin.mcap", []).metadata_records("armtrack.joint")[0]
    assert record["kind"] == name[:5] and float(record["tilt_sigma_deg"]) > 0


def test_a_trusted_field_steers_only_where_both_sensors_agree(chains):
    """Where one sensor's field is disturbed the joint filter does not take the magnetometers,
    and with them the joint is no worse than without."""
    runner, cli, d = chains
    rec, x, gyro_heading, average = _inputs(d / "elbow9_cal_fused.mcap")
    assert x.field_ok is not None and x.field_ok.mean() > 0.5  # calibrated and mostly undisturbed: trusted
    disturbed = np.zeros(len(x.t_s), bool)
    for seg in ("upper_arm", "forearm"):
        dist = rec.topic(f"/truth/{seg}/magnetic_disturbance")
        strong = np.linalg.norm(dist["vector"], axis=1) > 5e-6
        disturbed |= np.interp(x.t_s * 1e9, dist.t, strong.astype(float)) > 0.5
    assert disturbed.mean() > 0.02
    # the fusion's gates and the two fields' agreement in norm and dip leave some disturbed
    # samples in (a field turned without changing its norm or dip: measured 33 % of them, 93 %
    # of the others); the joint filter's own gate, through the predicted relative orientation,
    # takes out most of those (measured: used at 4 % of the disturbed samples, 93 % of the others)
    assert x.field_ok[disturbed].mean() < 0.5 * x.field_ok[~disturbed].mean()
    from armtrack.kinematics.joint_kernel import FLAG_MAG
    from armtrack.pipeline.kinematics.joint import track_joint
    tracked = track_joint(x, ArmGeometry(), fit=True, average_samples=average, gyro_heading=gyro_heading)
    used = (tracked.relative.flags & FLAG_MAG) > 0
    assert used[disturbed].mean() < 0.25 * used[~disturbed].mean()
    figures = {}
    for name in ("elbow9_cal", "elbow9_cal_nomag"):
        _run(runner, cli, "kinematics", d / f"{name}_fused.mcap", "--align", "motion", "--elbow-constraint", "-q",
             "-o", d / f"{name}_kin.mcap")
        ev = json.loads(_run(runner, cli, "evaluate", d / f"{name}_kin.mcap", "--json").output)
        figures[name] = ev["relative_orientation"]["/forearm/orientation/constrained"]["rmse_deg"]
    assert figures["elbow9_cal"] <= figures["elbow9_cal_nomag"] + 0.1, figures


def test_a_trusted_field_on_a_wobbling_strap_helps_the_joint_and_never_hurts_it(tmp_path):
    """A strapped elbow (the sensors wobble 8 deg on soft tissue), 9-axis, calibrated so that the
    fusion trusts the fields: the joint filter weights the fields by how far they agree with the
    joint and the tilts alone, so with them the relative orientation is better than without.
    (Weighted as a fixed 5 deg over 2 s, the field made this chain worse: 0.97 against 0.89 deg.)"""
    from click.testing import CliRunner

    from armtrack.cli.main import cli
    from armtrack.kinematics.joint_kernel import FLAG_MAG
    from armtrack.metrics import relative_orientation, relative_orientation_errors
    from armtrack.pipeline.kinematics.joint import track_joint
    from armtrack.quaternion import quaternion_interpolate

    runner = CliRunner()
    raw = tmp_path / "s.mcap"
    _run(runner, cli, "simulate", "--motion", "joint", "--duration", "60", "--rate", "40", "--profile", "modern",
         "--seed", "2", "--joint", "elbow", "--mounts", "random", "--geometry", "unknown", "--wobble", "8",
         "--local-disturbances", "0.02", "-q", "-o", raw)
    (tmp_path / "cal.json").write_bytes(read_mcap(raw, []).attachment("truth_calibration.json").data)
    rmse = {}
    for mode in ("auto", "ignore"):
        fused = tmp_path / f"f_{mode}.mcap"
        _run(runner, cli, "fuse", raw, "--cal", tmp_path / "cal.json", "--compensation", "off", "--magnetometer",
             mode, "-q", "-o", fused)
        rec, x, gyro_heading, average = _inputs(fused)
        tracked = track_joint(x, ArmGeometry(), fit=True, average_samples=average, gyro_heading=gyro_heading)
        if mode == "auto":
            assert ((tracked.relative.flags & FLAG_MAG) > 0).mean() > 0.5  # the fields were taken
        truth = relative_orientation(*(quaternion_interpolate(x.t_ns, rec.topic(f"/truth/{s}/orientation").t,
                                                              rec.topic(f"/truth/{s}/orientation")["quaternion"])
                                       for s in ("upper_arm", "forearm")))
        rmse[mode] = relative_orientation_errors(tracked.relative.q, truth, x.t_s - x.t_s[0] >= 5.0).rmse_deg
    # measured: 0.77 with the fields, 0.89 deg without
    assert rmse["auto"] < rmse["ignore"] - 0.05, rmse


def test_in_a_room_whose_field_changes_the_joint_gives_the_relative_orientation_back(tmp_path):
    """Two ideal sensors in a room of 5 uT/m (simulate --field-gradient): each fuses its own part
    of the room's field, so their relative orientation errs by what the field does between them
    (measured 1.33 deg RMSE, against 0.03 in a homogeneous field); the joint filter takes the
    forearm through the elbow and gives it back (measured 0.04)."""
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    runner = CliRunner()
    _run(runner, cli, "simulate", "--motion", "session", "--duration", "30", "--profile", "modern", "--rate", "100",
         "--seed", "3", "--ideal", "--field-gradient", "5", "-q", "-o", tmp_path / "room.mcap")
    _run(runner, cli, "fuse", tmp_path / "room.mcap", "-q", "-o", tmp_path / "fused.mcap")
    _run(runner, cli, "kinematics", tmp_path / "fused.mcap", "--elbow-constraint", "-q", "-o", tmp_path / "kin.mcap")
    rel = json.loads(_run(runner, cli, "evaluate", tmp_path / "kin.mcap", "--json").output)["relative_orientation"]
    own, joint = (rel[k]["rmse_deg"] for k in ("/forearm/orientation", "/forearm/orientation/constrained"))
    assert own > 0.8 and joint < 0.15, (own, joint)


def test_the_field_level_is_what_stays_over_a_window_not_the_white_noise():
    """field_level on seeded residuals of known make-up (in the plane normal to the field, as
    m2 - R^T m1 is): white noise of 1 deg per axis and sample averages out of 0.5 s windows; an
    error that holds for 2 s at a time (0.3 deg per axis) stays, and is what is measured."""
    from armtrack.kinematics.joint_filter import field_level

    rng = np.random.default_rng(11)
    n, dt = 60_000, 0.01
    t = np.arange(n) * dt
    plane = np.array([1.0, 1.0, 0.0])
    white = rng.normal(0.0, 1.0 * DEG, (n, 3)) * plane
    slow = rng.normal(0.0, 0.3 * DEG, (n // 200, 3)).repeat(200, axis=0) * plane  # a new value every 2 s
    # measured: 0.02, 0.298 and 1.004 deg
    assert np.degrees(field_level(t, white, dt, 0.5)) < 0.05
    assert abs(np.degrees(field_level(t, white + slow, dt, 0.5)) - 0.3) < 0.03
    # fields too sparse for a window to average: the per-sample level
    assert abs(np.degrees(field_level(t[::100], white[::100], 1.0, 0.5)) - 1.0) < 0.1


def test_too_little_motion_is_a_clear_error(chains, tmp_path):
    runner, cli, _ = chains
    # the upper arm hangs still while the elbow bends and turns: the axis's tilt tells nothing
    _run(runner, cli, "simulate", "--motion", "alignment", "--rate", "100", "--seed", "3", "--mounts", "random",
         "--geometry", "unknown", "-q", "-o", tmp_path / "a.mcap")
    _run(runner, cli, "fuse", tmp_path / "a.mcap", "-q", "-o", tmp_path / "af.mcap")
    r = _run(runner, cli, "kinematics", tmp_path / "af.mcap", "--align", "motion", "-o", tmp_path / "ak.mcap", code=1)
    assert r.stderr.startswith("Error: the arm never tilted the joint's axis enough (")
    assert r.stderr.rstrip().endswith("to find it without a magnetometer: raise the arm forward and sideways and "
                                      "turn it while bending the joint, for about 30 s")
    assert not (tmp_path / "ak.mcap").exists()
    _run(runner, cli, "simulate", "--motion", "static", "--duration", "20", "--rate", "100", "-q", "-o", tmp_path / "s.mcap")
    _run(runner, cli, "fuse", tmp_path / "s.mcap", "-q", "-o", tmp_path / "sf.mcap")
    r = _run(runner, cli, "kinematics", tmp_path / "sf.mcap", "--align", "motion", "-o", tmp_path / "sk.mcap", code=1)
    assert r.stderr == ("Error: the sensors hardly moved (0 moving samples): record the joint bending and stretching "
                        "while the whole arm turns and tilts, for about 30 s\n")


def test_an_exact_hinge_gives_the_exact_relative_orientation():
    """Ideal rates, ideal tilts, each filter's heading drifting its own way: the joint filter
    finds the true relative orientation."""
    rng = np.random.default_rng(4)
    n, dt = 6000, 0.01
    t = np.arange(n) * dt
    j = np.array([0.0, 0.6, 0.8])
    theta = 1.0 + 0.8 * np.sin(0.9 * t) + 0.2 * np.sin(3.1 * t + 1.0)
    # the upper sensor tumbles smoothly; its rate from the quaternion's own derivative
    rv = np.stack([0.9 * np.sin(0.31 * t), 0.7 * np.cos(0.23 * t + 0.5), 0.5 * np.sin(0.17 * t + 1.0)], axis=1)
    q1 = quaternion_from_rotation_vector(rv)
    c = quaternion_from_rotation_vector(np.array([0.3, -0.2, 0.9]))  # how the forearm sensor sits
    q_rel = quaternion_multiply(quaternion_from_rotation_vector(theta[:, None] * j), np.tile(c, (n, 1)))
    q2 = quaternion_multiply(q1, q_rel)

    def body_rate(q):
        d = quaternion_multiply(quaternion_conjugate(q[:-1]), q[1:])
        w = 2 * d[:, 1:] * np.sign(d[:, :1]) / dt
        return np.vstack([w[:1], w])  # sample k: the mean rate over the step before it

    w1, w2 = body_rate(q1), body_rate(q2)
    up1 = matrix_from_quaternion(q1)[:, 2, :]
    up2 = matrix_from_quaternion(q2)[:, 2, :]
    j2 = matrix_from_quaternion(c).T @ j  # the axis in S2
    model = JointModel("hinge", j, j2)
    q0 = quaternion_multiply(q_rel[0], quaternion_from_rotation_vector(np.radians([0.0, 0.0, 15.0])))
    res = relative_orientation(t, w1, w2, up1, up2, model, q0, JointFilterSettings(tilt_sigma=0.2 * DEG))
    err = np.degrees(rotation_angle(quaternion_multiply(quaternion_conjugate(res.q), q_rel)))
    assert err[500:].max() < 0.1, err.max()  # a 15 deg start error gone within 5 s
    del rng


def _reference_forward_and_rts(t, w1, w2, u1, u2, j1, j2, c, q0, P0):
    """The joint filter as plain numpy (hinge, average-sampled rates, no field), forwards and
    RTS backwards over the whole recording: what the kernels must give."""
    def skew(v):
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

    def exp_q(v):
        return quaternion_from_rotation_vector(v)

    def normals(v):
        a = np.cross(v, [1.0, 0, 0]) if abs(v[0]) < 0.9 else np.cross(v, [0, 1.0, 0])
        a /= np.linalg.norm(a)
        return a, np.cross(v, a)

    n = len(t)
    q, P = q0.copy(), P0.copy()
    qf, Pf, qp, Pp, F = np.empty((n, 4)), np.empty((n, 3, 3)), np.empty((n, 4)), np.empty((n, 3, 3)), np.empty((n, 3, 3))
    phi1_prev = phi2_prev = None
    for k in range(n):
        if k > 0:
            h = t[k] - t[k - 1]
            p1, p2 = w1[k] * h, w2[k] * h
            if k >= 2:  # Savage's two-sample coning term
                p1, p2 = p1 + np.cross(phi1_prev, p1) / 12, p2 + np.cross(phi2_prev, p2) / 12
            phi1_prev, phi2_prev = w1[k] * h, w2[k] * h
            R = matrix_from_quaternion(q)
            q = quaternion_normalize(quaternion_multiply(quaternion_multiply(q, exp_q(-R.T @ p1)), exp_q(p2)))
            D2 = matrix_from_quaternion(exp_q(p2))
            P = D2.T @ P @ D2 + np.eye(3) * (2 * c.gyro_var * h + c.scale_var * (w1[k] @ w1[k] + w2[k] @ w2[k]) * h * h)
            F[k] = D2.T
        step = t[1] - t[0] if k == 0 else t[k] - t[k - 1]
        qp[k], Pp[k] = q, P
        R = matrix_from_quaternion(q)
        dx = np.zeros(3)
        rows = []
        h_t = R.T @ u1[k]
        for e in normals(h_t):
            rows.append((np.cross(e, h_t), e @ (u2[k] - h_t), c.tilt_var / step))
        for e in normals(j1):
            rows.append((-np.cross(R.T @ e, j2), e @ (j1 - R @ j2), c.joint_var / step))
        for H, z, r in rows:  # sequential scalar updates, Joseph form
            s = H @ P @ H + r
            K = P @ H / s
            dx = dx + K * (z - H @ dx)
            A = np.eye(3) - np.outer(K, H)
            P = A @ P @ A.T + r * np.outer(K, K)
        q = quaternion_normalize(quaternion_multiply(q, exp_q(dx)))
        qf[k], Pf[k] = q, P
    qs = qf.copy()
    for k in range(n - 2, -1, -1):
        e = quaternion_multiply(quaternion_conjugate(qp[k + 1]), qs[k + 1])
        e = e if e[0] >= 0 else -e
        v = 2 * np.arctan2(np.linalg.norm(e[1:]), e[0]) * e[1:] / max(np.linalg.norm(e[1:]), 1e-300)
        G = Pf[k] @ F[k + 1].T @ np.linalg.inv(Pp[k + 1])
        qs[k] = quaternion_normalize(quaternion_multiply(qf[k], exp_q(G @ v)))
    return qf, qs


def test_the_kernels_match_a_numpy_reference():
    from armtrack.kinematics.joint_kernel import joint_forward, smooth_range

    rng = np.random.default_rng(7)
    n = 400
    t = np.cumsum(rng.uniform(0.008, 0.012, n))
    w1, w2 = rng.normal(0, 1.0, (n, 3)), rng.normal(0, 1.5, (n, 3))
    u1 = rng.normal(size=(n, 3))
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 = u1 + rng.normal(0, 0.05, (n, 3))
    u2 /= np.linalg.norm(u2, axis=1, keepdims=True)
    j1, j2 = np.array([0.0, 0.6, 0.8]), np.array([1.0, 0.0, 0.0])
    settings = JointFilterSettings()
    model = JointModel("hinge", j1, j2)
    c = coefficients(settings, model, True, 1.0 * DEG, 2.0 * DEG, settings.mag_sigma)
    q0 = quaternion_normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    P0 = initial_covariance(settings, u2[0])
    qf, qp, d2 = np.empty((n, 4)), np.empty((n, 4)), np.empty((n, 4))
    pf, pp = np.empty((n, 6)), np.empty((n, 6))
    res, tres, flags = np.empty(n), np.empty(n), np.zeros(n, np.uint8)
    joint_forward(t, w1, w2, u1, u2, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), j1, j2, c, q0, P0, 0,
                  qf, pf, qp, pp, d2, res, tres, np.empty((n, 3)), flags)
    ref_f, ref_s = _reference_forward_and_rts(t, w1, w2, u1, u2, j1, j2, c, q0, P0)
    np.testing.assert_allclose(np.abs(np.sum(qf * ref_f, axis=1)), 1.0, atol=1e-12)
    qs = np.empty((n, 4))
    smooth_range(qf, pf, qp, pp, d2, 0, n - 1, qs)  # the whole recording as one block
    np.testing.assert_allclose(np.abs(np.sum(qs * ref_s, axis=1)), 1.0, atol=1e-10)


def test_the_fixed_lag_uses_the_data_up_to_the_lag_past_a_block_and_no_further():
    """The joint filter's samples of a block are the same whether the recording goes on past the
    block's lag or not (it looks no further), and not the same as without the lag."""
    rng = np.random.default_rng(7)
    n = 3000
    t = np.arange(n) * 0.01
    w1, w2 = rng.normal(0, 1.0, (n, 3)), rng.normal(0, 1.5, (n, 3))
    up1 = rng.normal(0, 0.3, (n, 3)) + [0, 0, 1]
    up2 = rng.normal(0, 0.3, (n, 3)) + [0, 0.2, 1]
    model = JointModel("hinge", np.array([0.0, 0.6, 0.8]), np.array([1.0, 0.0, 0.0]))
    q0 = quaternion_normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    settings = JointFilterSettings(adapt=False, block_s=5.0, lag_s=2.5)  # 500 and 250 samples
    whole = relative_orientation(t, w1, w2, up1, up2, model, q0, settings).q
    # the recording cut 250 samples past the first block's end: that block is the same
    cut = relative_orientation(t[:750], w1[:750], w2[:750], up1[:750], up2[:750], model, q0, settings).q
    np.testing.assert_array_equal(cut[:500], whole[:500])
    # cut at the block's end, its last samples lose what came after
    short = relative_orientation(t[:500], w1[:500], w2[:500], up1[:500], up2[:500], model, q0, settings).q
    assert np.abs(short[450:500] - whole[450:500]).max() > 1e-6


def test_arm_json_carries_the_joint_and_refuses_half_of_it():
    g = ArmGeometry(joint="hinge", flexion_axis=(0.0, 0.6, 0.8), forearm_axis=(1.0, 0.0, 0.0))
    assert ArmGeometry.from_json(g.to_json()) == g
    with pytest.raises(ArmtrackError, match="give both flexion_axis and forearm_axis"):
        ArmGeometry(flexion_axis=(0.0, 0.6, 0.8))
    with pytest.raises(ArmtrackError, match="forearm_axis must be a unit vector"):
        ArmGeometry(flexion_axis=(0.0, 0.6, 0.8), forearm_axis=(1.0, 1.0, 0.0))


def test_insufficient_motion_is_an_armtrack_error():
    assert issubclass(InsufficientMotionError, ArmtrackError)


def test_a_strap_that_wobbles_does_not_break_the_joint(tmp_path):
    """Soft tissue: both sensors wobble up to 10 deg about their mean mounts."""
    from click.testing import CliRunner

    from armtrack.cli.main import cli
    from armtrack.kinematics.joint_axes import estimate_joint_axes

    runner = CliRunner()
    _run(runner, cli, "simulate", "--motion", "joint", "--duration", "90", "--rate", "100", "--profile", "modern",
         "--seed", "31", "--joint", "hinge", "--mounts", "random", "--geometry", "unknown", "--six-axis",
         "--wobble", "10", "-q", "-o", tmp_path / "w.mcap")
    _run(runner, cli, "fuse", tmp_path / "w.mcap", "--compensation", "off", "-q", "-o", tmp_path / "wf.mcap")
    _, x, _, _ = _inputs(tmp_path / "wf.mcap")
    axes = estimate_joint_axes(x.t_s, x.q1, x.q2, x.w1, x.w2)
    g = _truth_geometry(tmp_path / "w.mcap")
    assert axes.kind == "hinge"  # a wobbling hinge is still a hinge
    # measured: 0.2 / 0.6 deg from the mean mounts' axes
    assert _angle_deg(axes.axis_upper, matrix_from_quaternion(np.asarray(g.upper_mount))[0]) < 3.0
    assert _angle_deg(axes.axis_forearm, matrix_from_quaternion(np.asarray(g.forearm_mount))[0]) < 3.0
    _run(runner, cli, "kinematics", tmp_path / "wf.mcap", "--align", "motion", "--elbow-constraint", "-q",
         "-o", tmp_path / "wk.mcap")
    ev = json.loads(_run(runner, cli, "evaluate", tmp_path / "wk.mcap", "--json").output)
    # the sensors' relative orientation, wobble and all (measured 1.8 deg); the segments' flexion
    # carries the wobble about the axis, which no sensor-borne method can tell from flexion (4.1 deg)
    assert ev["relative_orientation"]["/forearm/orientation/constrained"]["rmse_deg"] < 3.0
    assert ev["joints"]["elbow_flexion"]["offset_free_rmse_deg"] < 5.0


def test_without_an_arm_json_the_mounts_come_from_the_motion(chains):
    """A recording of sensors a user strapped on (no arm.json): kinematics finds the joint
    without being asked; with an arm.json it takes that file's mounts."""
    runner, cli, d = chains
    r = _run(runner, cli, "kinematics", d / "hinge6_fused.mcap", "--elbow-constraint", "-o", d / "auto.mcap")
    assert "alignment: motion (the joint's axes and centre, no pose)" in r.stderr.splitlines()[0]
    (d / "plain_arm.json").write_text(ArmGeometry().to_json())
    r = _run(runner, cli, "kinematics", d / "hinge6_fused.mcap", "--arm", d / "plain_arm.json", "-o", d / "plain.mcap")
    assert "alignment: none (the mounts of arm.json)" in r.stderr.splitlines()[0]


def test_of_elbow_fits_the_motion_cannot_tell_apart_the_one_nearest_90_degrees_wins():
    """A strapped elbow gave two solutions 0.5 % apart in cost, 74 and 90 deg between the axes
    (the first put the flexion 6.6 deg off): within the cost's own spread the anatomy decides;
    beyond it the cost does."""
    from types import SimpleNamespace

    from armtrack.kinematics.elbow_fit import _most_likely

    t = np.arange(0, 120, 0.01)  # 60 windows of 2 s: a spread of sqrt(2 / 240), 9 %
    fit = lambda cost, apart_deg: SimpleNamespace(cost=cost, x=np.r_[0, 0, 0, 0, np.cos(np.radians(apart_deg))])  # noqa: E731
    near, far = fit(2.930, 89.8), fit(2.915, 73.8)
    assert _most_likely([near, far], t) is near
    assert _most_likely([fit(3.3, 89.8), far], t) is far  # 13 % dearer: the motion tells
    assert _most_likely([far], t) is far


def test_the_axis_fits_jacobians_are_the_derivatives_of_their_residuals():
    """The hinge's and the elbow's residuals against scipy's central differences, on random
    orientations in three windows, one of them in two runs (the window sums must gather both)."""
    from scipy.optimize._numdiff import approx_derivative

    from armtrack.kinematics.axis_fit import window_sums
    from armtrack.kinematics.elbow_fit import _elbow_jacobian, _elbow_residual
    from armtrack.kinematics.hinge_fit import _hinge_jacobian, _hinge_residual

    rng = np.random.default_rng(11)
    n = 90
    r1 = matrix_from_quaternion(quaternion_normalize(rng.normal(size=(n, 4))))
    r2 = matrix_from_quaternion(quaternion_normalize(rng.normal(size=(n, 4))))
    win = np.repeat([0, 1, 0, 2], [20, 30, 10, 30])
    x = rng.normal(size=(n, 2))
    np.testing.assert_allclose(window_sums(win, x, 3), [[np.sum(x[win == k, c]) for c in (0, 1)] for k in range(3)],
                               rtol=1e-12)
    p = np.array([1.1, 0.3, 2.0, -0.7])
    np.testing.assert_allclose(_hinge_jacobian(p, r1, r2, win),
                               approx_derivative(_hinge_residual, p, method="3-point", args=(r1, r2, win)), atol=1e-6)
    p = np.r_[p, 0.05, 0.4, -1.2, 2.5]
    np.testing.assert_allclose(_elbow_jacobian(p, r1, r2, win).toarray(),
                               approx_derivative(_elbow_residual, p, method="3-point", args=(r1, r2, win)), atol=1e-6)


@pytest.mark.parametrize("field, value, expect", [
    ("heading", float("nan"), "the subject's heading must be a finite angle, got nan"),
    ("upper_sensor", [0.0, float("inf"), 0.0], "upper_sensor must be a finite position (x, y, z) in m"),
    ("forearm_mount", [float("nan"), 0.0, 0.0, 0.0], "forearm_mount must be a unit quaternion (w, x, y, z)"),
    ("flexion_axis", [float("nan"), 0.0, 1.0], "arm.json: flexion_axis must be a unit vector"),
])
def test_an_arm_json_with_nan_or_inf_is_refused(field, value, expect):
    d = json.loads(ArmGeometry(flexion_axis=(0.0, 0.0, 1.0), forearm_axis=(0.0, 1.0, 0.0)).to_json())
    d[field] = value
    with pytest.raises(ArmtrackError, match=expect.replace("(", r"\(").replace(")", r"\)")):
        ArmGeometry.from_json(json.dumps(d))
