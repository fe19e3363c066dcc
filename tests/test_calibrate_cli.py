"""armtrack calibrate fit / apply: outputs, the pipeline into fuse, and every bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import sqrtm

from armtrack.calibration.cal_json import apply_sensor
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.writer import McapWriter


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A simulated calibration followed by fast motion, and its fitted cal.json."""
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    d = tmp_path_factory.mktemp("calibrate")
    sim = d / "sim.mcap"
    r = CliRunner().invoke(cli, ["simulate", "--motion", "calibration+fast", "--duration", "30", "--seed", "2",
                                 "-q", "-o", str(sim)])
    assert r.exit_code == 0, r.output
    cal = d / "cal.json"
    r = CliRunner().invoke(cli, ["calibrate", "fit", str(sim), "-o", str(cal)])
    assert r.exit_code == 0, r.output
    return d, sim, cal, r.stderr


def _write(path, t_ns, gyro, acc, mag=None, mag_t=None, segment="upper_arm"):
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.write_topic(f"/{segment}/imu", "sensor_msgs/msg/Imu",
                      {"t": t_ns, "angular_velocity": gyro, "linear_acceleration": acc}, frame_id=segment)
        if mag is not None:
            w.write_topic(f"/{segment}/mag", "sensor_msgs/msg/MagneticField",
                          {"t": t_ns if mag_t is None else mag_t, "magnetic_field": mag}, frame_id=segment)
        w.finish()


def test_fit_writes_the_documented_schema_and_reports_quality(session):
    d, sim, cal_path, stderr = session
    cal = json.loads(cal_path.read_text())
    assert cal["format"] == "armtrack-calibration" and cal["version"] == 1
    assert cal["source"]["file"] == "sim.mcap" and len(cal["source"]["sha256"]) == 64
    assert cal["created"].endswith("+00:00")
    for seg in ("upper_arm", "forearm"):
        block = cal["segments"][seg]
        assert np.shape(block["gyroscope"]["bias"]) == (3,) and np.shape(block["gyroscope"]["matrix"]) == (3, 3)
        assert np.shape(block["accelerometer"]["bias"]) == (3,) and np.shape(block["accelerometer"]["matrix"]) == (3, 3)
        assert np.shape(block["magnetometer"]["hard_iron"]) == (3,)
        assert np.shape(block["magnetometer"]["soft_iron"]) == (3, 3)
        assert len(block["accelerometer"]["quality"]["pose_residual_mg"]) == block["accelerometer"]["quality"]["poses"]
    lines = stderr.splitlines()
    assert [line.split(":")[0] for line in lines[:6]] == [
        "forearm gyroscope", "forearm accelerometer", "forearm magnetometer",
        "upper_arm gyroscope", "upper_arm accelerometer", "upper_arm magnetometer"]
    assert " mg, max " in lines[1] and "% beyond noise" in lines[2] and "coverage" in lines[2]


def test_fit_recovers_the_simulated_errors_closely_enough_for_fusion(session, runner, cli):
    """calibrate -> apply -> fuse meets fuse's accuracy targets in the accelerometer's frame.

    |a| = g cannot see how the accelerometer's axes are turned inside the package (about 1 deg
    here): the calibrated frame is the accelerometer's, and the remaining offset from the true
    sensor frame is the sensor-to-segment alignment's job. So the truth is expressed in that
    frame, q_truth (x) q(R_a), R_a the rotation part of the true accelerometer matrix.
    """
    from armtrack.metrics import evaluate_orientation
    from armtrack.quaternion import quaternion_from_matrix, quaternion_multiply

    d, sim, cal_path, _ = session
    calibrated = d / "calibrated.mcap"
    r = runner.invoke(cli, ["calibrate", "apply", str(sim), "--cal", str(cal_path), "-o", str(calibrated)])
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines()[0].startswith("/forearm/imu/calibrated: ")
    fused = d / "fused.mcap"
    r = runner.invoke(cli, ["fuse", str(calibrated), "-o", str(fused), "-q"])
    assert r.exit_code == 0, r.output
    rec = read_mcap(fused, None)
    truth = json.loads(rec.attachment("truth_calibration.json").data)
    limits = {"upper_arm": 1.0, "forearm": 1.5}
    for seg, limit in limits.items():
        a_true = np.array(truth["segments"][seg]["accelerometer"]["matrix"])
        rotation = a_true @ np.linalg.inv(np.real(sqrtm(a_true.T @ a_true)))
        est, ref = rec.topic(f"/{seg}/orientation"), rec.topic(f"/truth/{seg}/orientation")
        in_acc_frame = quaternion_multiply(ref["quaternion"], quaternion_from_matrix(rotation)[None])
        assert evaluate_orientation(est.t, est["quaternion"], ref.t, in_acc_frame).total_rmse_deg <= limit
        assert evaluate_orientation(est.t, est["quaternion"], ref.t, ref["quaternion"]).total_rmse_deg <= 2.0


def test_apply_adds_calibrated_topics_and_the_attachment(session, runner, cli):
    d, sim, cal_path, _ = session
    out = d / "applied.mcap"
    r = runner.invoke(cli, ["calibrate", "apply", str(sim), "--cal", str(cal_path), "-o", str(out), "-q"])
    assert r.exit_code == 0 and r.output == ""
    cal = json.loads(cal_path.read_text())
    src, rec = read_mcap(sim, None), read_mcap(out, None)
    assert set(rec.topics) == set(src.topics) | {f"/{s}/{k}/calibrated" for s in ("upper_arm", "forearm")
                                                   for k in ("imu", "mag")}
    for seg in ("upper_arm", "forearm"):
        raw, calibrated = src.topic(f"/{seg}/imu"), rec.topic(f"/{seg}/imu/calibrated")
        np.testing.assert_array_equal(calibrated.t, raw.t)
        np.testing.assert_allclose(calibrated["angular_velocity"],
                                   apply_sensor(raw["angular_velocity"], cal["segments"][seg]["gyroscope"], "gyroscope"))
        m = rec.topic(f"/{seg}/mag/calibrated")["magnetic_field"]
        np.testing.assert_allclose(m, apply_sensor(src.topic(f"/{seg}/mag")["magnetic_field"],
                                                   cal["segments"][seg]["magnetometer"], "magnetometer"))
        np.testing.assert_array_equal(rec.topic(f"/{seg}/imu")["linear_acceleration"],
                                      raw["linear_acceleration"])  # the raw data is kept
    assert json.loads(rec.attachment("calibration.json").data) == cal
    # applying again replaces the calibrated topics instead of doubling them
    again = d / "again.mcap"
    r = runner.invoke(cli, ["calibrate", "apply", str(out), "--cal", str(cal_path), "-o", str(again), "-q"])
    assert r.exit_code == 0
    rec2 = read_mcap(again, None)
    assert set(rec2.topics) == set(rec.topics)
    assert [a.name for a in rec2.attachments].count("calibration.json") == 1


def test_apply_in_a_pipeline(session):
    d, sim, cal_path, _ = session
    env = dict(os.environ)
    with open(sim, "rb") as f:
        p = subprocess.run([sys.executable, "-m", "armtrack.cli.main", "calibrate", "apply", "-", "--cal", str(cal_path),
                            "-o", "-", "-q"], stdin=f, capture_output=True, env=env, timeout=120,
                           cwd=d)  # not the checkout: its source folder armtrack/ is not the installed package
    assert p.returncode == 0, p.stderr.decode()
    out = d / "piped.mcap"
    out.write_bytes(p.stdout)
    assert "/upper_arm/imu/calibrated" in read_mcap(out, None).topics


def test_fit_only_some_sensors(session, runner, cli, tmp_path):
    d, sim, _, _ = session
    out = tmp_path / "mag.json"
    r = runner.invoke(cli, ["calibrate", "fit", str(sim), "--mag", "--mag-model", "diag", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    cal = json.loads(out.read_text())
    assert set(cal["segments"]["forearm"]) == {"magnetometer"}
    assert cal["segments"]["forearm"]["magnetometer"]["model"] == "diag"
    assert np.allclose(cal["segments"]["forearm"]["magnetometer"]["soft_iron"],
                       np.diag(np.diag(cal["segments"]["forearm"]["magnetometer"]["soft_iron"])))


# --- bad input: one Error line each, exit 1, and no cal.json left behind ---------------------------------


def _fails(runner, cli, args, out, expected):
    r = runner.invoke(cli, args)
    assert r.exit_code == 1, r.output
    assert r.stderr.startswith("Error: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert expected in r.stderr, r.stderr
    assert not out.exists() and not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]
    return r.stderr


def test_no_static_intervals(tmp_path, runner, cli):
    rng = np.random.default_rng(1)
    n = 3000
    t = np.arange(n) * 10_000_000
    path = tmp_path / "moving.mcap"
    _write(path, t, rng.normal(0, 1.0, (n, 3)), rng.normal(0, 2.0, (n, 3)) + [0, 0, 9.81])
    out = tmp_path / "cal.json"
    _fails(runner, cli, ["calibrate", "fit", str(path), "--gyro", "-o", str(out)], out,
           "upper_arm: no static intervals found (still for at least 0.5 s")


def test_too_few_poses(tmp_path, runner, cli):
    out = tmp_path / "cal.json"
    sim = tmp_path / "static.mcap"
    r = runner.invoke(cli, ["simulate", "--motion", "static", "--duration", "10", "--seed", "1", "-q", "-o", str(sim)])
    assert r.exit_code == 0
    msg = _fails(runner, cli, ["calibrate", "fit", str(sim), "--accel", "-o", str(out)], out,
                 "the accelerometer fit needs at least 9 distinct static poses, and the recording has 1")
    assert "in 8 or more other orientations" in msg


def test_magnetometer_that_moved_too_little(tmp_path, runner, cli):
    out = tmp_path / "cal.json"
    sim = tmp_path / "static.mcap"
    runner.invoke(cli, ["simulate", "--motion", "static", "--duration", "10", "--seed", "1", "-q", "-o", str(sim)])
    _fails(runner, cli, ["calibrate", "fit", str(sim), "--mag", "-o", str(out)], out,
           "the magnetometer moved too little: its samples cover")


def test_saturated_sensor(tmp_path, runner, cli):
    rng = np.random.default_rng(2)
    n = 3000
    t = np.arange(n) * 10_000_000
    acc = np.clip(rng.normal(0, 0.02, (n, 3)) + [0, 0, 9.81], -4.9, 4.9)  # a +-0.5 g range
    path = tmp_path / "clipped.mcap"
    _write(path, t, rng.normal(0, 0.005, (n, 3)), acc)
    out = tmp_path / "cal.json"
    _fails(runner, cli, ["calibrate", "fit", str(path), "--accel", "-o", str(out)], out,
           "the accelerometer of upper_arm is saturated: 100% of its samples sit at the rail (+-4.9 SI)")


def test_nan_samples(session, tmp_path, runner, cli):
    d, sim, _, _ = session
    rec = read_mcap(sim, None)
    imu = rec.topic("/upper_arm/imu")
    gyro = imu["angular_velocity"].copy()
    gyro[100:103] = np.nan
    path = tmp_path / "nan.mcap"
    mag = rec.topic("/upper_arm/mag")
    _write(path, imu.t, gyro, imu["linear_acceleration"], mag["magnetic_field"], mag.t)
    out = tmp_path / "cal.json"
    _fails(runner, cli, ["calibrate", "fit", str(path), "-o", str(out)], out,
           "/upper_arm/imu has 3 samples with NaN or infinite values (the first 1.000 s in); "
           "calibrate fits complete samples only: pass --skip-nan to leave them out")
    r = runner.invoke(cli, ["calibrate", "fit", str(path), "--skip-nan", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "Warning: upper_arm: 3 IMU samples with NaN left out (--skip-nan)" in r.stderr


def test_apply_with_a_bad_calibration(session, tmp_path, runner, cli):
    d, sim, _, _ = session
    out = tmp_path / "out.mcap"
    bad = tmp_path / "bad.json"
    bad.write_text('{"segments": {"upper_arm": {"gyroscope": {"bias": [0, 0], "matrix": [[1,0,0],[0,1,0],[0,0,1]]}}}}')
    _fails(runner, cli, ["calibrate", "apply", str(sim), "--cal", str(bad), "-o", str(out)], out,
           "segments.upper_arm.gyroscope.bias must be (3,) finite numbers")
    other = tmp_path / "other.json"
    other.write_text('{"segments": {"left_leg": {}}}')
    _fails(runner, cli, ["calibrate", "apply", str(sim), "--cal", str(other), "-o", str(out)], out,
           "has no calibration for forearm, upper_arm (it has left_leg)")
    _fails(runner, cli, ["calibrate", "apply", str(sim), "--cal", str(tmp_path / "missing.json"), "-o", str(out)], out,
           "cannot read")


def test_allan_deviation_plot_and_figures(tmp_path, runner, cli):
    from armtrack.device.profiles import profile

    sim = tmp_path / "still.mcap"
    r = runner.invoke(cli, ["simulate", "--motion", "static", "--duration", "300", "--seed", "3", "-q", "-o", str(sim)])
    assert r.exit_code == 0
    png = tmp_path / "allan.png"
    r = runner.invoke(cli, ["calibrate", "allan", str(sim), "--segment", "forearm", "-o", str(png)])
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    arw = [float(v) for v in r.output.split("angle random walk [")[1].split("]")[0].split(",")]
    expected = np.degrees(profile("paper").gyro.noise_density) * 60  # deg/sqrt(h)
    np.testing.assert_allclose(arw, expected, rtol=0.05)
    assert r.output.startswith("forearm gyroscope, 300 s still: angle random walk [")
    r = runner.invoke(cli, ["calibrate", "allan", str(sim), "--segment", "leg", "-o", str(png)])
    assert r.exit_code == 1 and "has no /leg/imu (it has forearm, upper_arm); choose with --segment" in r.stderr


def test_fit_window_and_a_field_that_changed(tmp_path, runner, cli):
    """A field that changes mid-recording fits no ellipsoid: say so, and fit a stretch with --start/--end."""
    rng = np.random.default_rng(4)
    n = 6000
    t = np.arange(n) * 10_000_000
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    field = d * 45e-6 + rng.normal(0, 0.3e-6, (n, 3))
    field[n // 2:] += [0, 0, 60e-6]  # a magnet attached half way through
    path = tmp_path / "magnet.mcap"
    _write(path, t, rng.normal(0, 0.005, (n, 3)), np.tile([0, 0, 9.81], (n, 1)), field)
    out = tmp_path / "cal.json"
    _fails(runner, cli, ["calibrate", "fit", str(path), "--mag", "-o", str(out)], out,
           "the magnetometer samples do not lie on one ellipsoid")
    r = runner.invoke(cli, ["calibrate", "fit", str(path), "--mag", "--start", "35", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    mag = json.loads(out.read_text())["segments"]["upper_arm"]["magnetometer"]
    np.testing.assert_allclose(mag["hard_iron"], [0, 0, 60e-6], atol=0.2e-6)
    assert json.loads(out.read_text())["settings"]["start_s"] == 35
    other = tmp_path / "other.json"
    _fails(runner, cli, ["calibrate", "fit", str(path), "--mag", "--start", "35", "--end", "20", "-o", str(other)], other,
           "--end (20 s) must come after --start (35 s)")
