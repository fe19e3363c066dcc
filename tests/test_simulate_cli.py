"""armtrack simulate: the file it writes, reproducibility, error statistics, bad options."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtrack.device.profiles import profile
from armtrack.formats.mcap.reader import read_mcap
from armtrack.simulation.simulator import SimulationSettings, simulate


@pytest.fixture(scope="module")
def fast_file(tmp_path_factory):
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    path = tmp_path_factory.mktemp("sim") / "fast.mcap"
    result = CliRunner().invoke(cli, ["simulate", "--motion", "fast", "--duration", "20", "--rate", "200",
                                      "--profile", "paper", "--seed", "1", "-o", str(path)])
    assert result.exit_code == 0, result.output
    assert result.stderr == (
        "simulated 20.00 s of fast (paper profile, seed 1): 4000 IMU samples per segment, 11 topics\n"
    )
    return path


def test_topics_and_attachments(fast_file):
    rec = read_mcap(fast_file, None)
    assert sorted(rec.channels) == sorted([
        "/upper_arm/imu", "/upper_arm/mag", "/forearm/imu", "/forearm/mag",
        "/truth/upper_arm/orientation", "/truth/forearm/orientation",
        "/truth/upper_arm/angular_velocity", "/truth/forearm/angular_velocity",
        "/truth/arm/elbow", "/truth/arm/wrist", "/truth/arm/joint_angles",
    ])
    assert len(rec.topic("/upper_arm/imu")) == 4000
    assert len(rec.topic("/upper_arm/mag")) == 1000  # the HMC5843 runs at 50 Hz
    joints = rec.topic("/truth/arm/joint_angles")
    assert joints.strings["name"] == ["shoulder_horizontal", "shoulder_elevation", "shoulder_rotation",
                                      "elbow_flexion", "forearm_pronation", "shoulder_isb_plane_of_elevation",
                                      "shoulder_isb_elevation", "shoulder_isb_axial_rotation", "shoulder_flexion",
                                      "shoulder_abduction"]
    assert joints["position"].shape == (4000, 10)
    assert np.isfinite(joints["velocity"][:, :5]).all() and np.isnan(joints["velocity"][:, 5:]).all()
    cal = json.loads(rec.attachment("truth_calibration.json").data)
    for seg in ("upper_arm", "forearm"):
        assert set(cal["segments"][seg]) == {"gyroscope", "accelerometer", "magnetometer"}
        assert np.shape(cal["segments"][seg]["accelerometer"]["matrix"]) == (3, 3)
        assert np.shape(cal["segments"][seg]["magnetometer"]["soft_iron"]) == (3, 3)
    arm = json.loads(rec.attachment("arm.json").data)
    assert arm["upper_arm_length"] == 0.30 and arm["forearm_length"] == 0.26


def test_byte_identical_for_the_same_seed(tmp_path, runner, cli):
    args = ["simulate", "--motion", "calibration+swing", "--duration", "5", "-q"]
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    for path, seed in ((a, "7"), (b, "7"), (c, "8")):
        assert runner.invoke(cli, args + ["--seed", seed, "-o", str(path)]).exit_code == 0
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_calibration_truth_undoes_the_errors(fast_file):
    """The attachment's corrections, applied to the raw static data, give back the truth."""
    sim = simulate(SimulationSettings(motion="static", duration_s=30, seed=3))
    for seg, rec in sim.recordings.items():
        cal = sim.calibration_truth["segments"][seg]
        acc = (np.array(cal["accelerometer"]["matrix"]) @ (rec.accel - cal["accelerometer"]["bias"]).T).T
        gyro = (np.array(cal["gyroscope"]["matrix"]) @ (rec.gyro - cal["gyroscope"]["bias"]).T).T
        truth = sim.truth.sensors[seg]
        spec = profile("paper")
        # what remains is white noise, drift and quantization: within a few sigma on average
        assert np.abs((acc - truth.specific_force).mean(axis=0)).max() < 0.01  # m/s^2
        assert np.abs((gyro - truth.angular_velocity).mean(axis=0)).max() < 3 * spec.gyro.bias_random_walk * np.sqrt(30) + 1e-3


def test_noise_matches_the_profile():
    sim = simulate(SimulationSettings(motion="static", duration_s=60, seed=4, rate_hz=100))
    spec = profile("paper")
    for rec in sim.recordings.values():
        sigma = np.diff(rec.gyro, axis=0).std(axis=0) / np.sqrt(2)  # differences cancel bias and drift
        expected = spec.gyro.noise_density * np.sqrt(100)
        np.testing.assert_allclose(sigma, expected, rtol=0.05)
        sigma_a = np.diff(rec.accel, axis=0).std(axis=0) / np.sqrt(2)
        np.testing.assert_allclose(sigma_a, spec.accel.noise_density * np.sqrt(100), rtol=0.05)


def test_ideal_sensors_equal_the_truth_up_to_quantization():
    sim = simulate(SimulationSettings(motion="fast", duration_s=10, seed=5, sensor_errors=False))
    spec = profile("paper")
    for seg, rec in sim.recordings.items():
        truth = sim.truth.sensors[seg]
        assert np.abs(rec.gyro - truth.angular_velocity).max() <= spec.gyro.lsb
        ok = ~rec.saturated
        assert np.abs(rec.accel[ok] - truth.specific_force[ok]).max() <= spec.accel.lsb


def test_dropouts_and_jitter():
    sim = simulate(SimulationSettings(motion="slow", duration_s=30, seed=6, dropout_rate_per_s=0.5,
                                      jitter_s=0.0005))
    rec = sim.recordings["upper_arm"]
    assert len(rec.t_ns) < len(sim.truth.t_ns)
    assert (np.diff(rec.t_ns) > 0).all()


def test_jittered_stamps_never_precede_the_clocks_zero(tmp_path, runner, cli):
    """The first sample's jitter is clipped at 0 (a stamp below 0 cannot be written)."""
    firsts = [simulate(SimulationSettings(motion="static", duration_s=1, seed=s, jitter_s=0.001)).recordings[seg].t_ns[0]
              for s in range(3) for seg in ("upper_arm", "forearm")]
    assert min(firsts) == 0 and max(firsts) > 0
    out = tmp_path / "j.mcap"
    assert runner.invoke(cli, ["simulate", "--motion", "static", "--duration", "1", "--jitter", "0.001",
                               "-q", "-o", str(out)]).exit_code == 0


@pytest.mark.parametrize("args, expect", [
    (["--motion", "jog"], "unknown motion 'jog'; motions: static, slow, fast, swing, calibration, alignment, session, joint"),
    (["--duration", "-1"], "duration must be positive"),
    (["--rate", "0"], "rate must be positive"),
    (["--dropouts", "-1"], "the dropout rate must be >= 0 and finite (events per second), got -1"),
    (["--disturbances", "-0.5"], "the disturbance rate must be >= 0 and finite (events per second), got -0.5"),
    (["--jitter", "-0.001"], "the stamp jitter must be >= 0 and finite (s), got -0.001"),
    (["--mount", "forearm=0,inf,0"], "--mount forearm=0,inf,0: give SEGMENT=RX,RY,RZ in deg"),
    (["--upper-arm-length", "3"], "segment lengths must be between 0 and 1 m"),
    (["--field-gradient", "-2"], "--field-gradient -2: give the field's change per metre in uT/m, 0 or more"),
])
def test_bad_options(tmp_path, runner, cli, args, expect):
    out = tmp_path / "x.mcap"
    result = runner.invoke(cli, ["simulate", *args, "-o", str(out)])
    assert result.exit_code == 1
    assert result.stderr.startswith(f"Error: {expect}")
    assert not out.exists()


def test_the_simulators_numbers_are_checked_in_the_library_too():
    from armtrack.errors import ArmtrackError

    for kw, expect in ((dict(duration_s=float("inf")), "duration must be positive and finite"),
                       (dict(rate_hz=float("nan")), "rate must be positive and finite"),
                       (dict(impact_rate_per_s=float("inf")), "the impact rate must be >= 0 and finite"),
                       (dict(local_disturbance_rate_per_s=-1.0), "the local disturbance rate must be >= 0"),
                       (dict(field_gradient=float("nan")), "the field gradient must be >= 0 and finite")):
        with pytest.raises(ArmtrackError, match=expect):
            simulate(SimulationSettings(motion="static", **kw))


def test_a_negative_seed_is_refused(tmp_path, runner, cli):
    out = tmp_path / "x.mcap"
    result = runner.invoke(cli, ["simulate", "--seed", "-1", "-o", str(out)])
    assert result.exit_code == 2 and "Error: Invalid value for '--seed': -1 is not in the range x>=0." in result.output
    assert not out.exists()


def test_magnetic_disturbances_are_written_as_truth():
    from armtrack.simulation.simulator import Environment

    sim = simulate(SimulationSettings(motion="static", duration_s=60, seed=9, disturbance_rate_per_s=0.1,
                                      sensor_errors=False))
    assert sim.disturbance is not None and np.abs(sim.disturbance).max() > 5e-6
    rec = sim.recordings["forearm"]
    norm = np.linalg.norm(rec.mag, axis=1)
    disturbed = np.linalg.norm(sim.disturbance, axis=1) > 5e-6
    field = Environment().field
    assert np.abs(norm[~disturbed & (np.linalg.norm(sim.disturbance, axis=1) == 0)] - field).max() < 1e-6
    assert np.abs(norm[disturbed] - field).max() > 3e-6


def test_a_room_gradient_changes_the_field_alone_and_is_recorded(tmp_path, runner, cli):
    """--field-gradient moves what the magnetometers read by up to the gradient times how far the
    sensors move; the gyros read as without it, and the record says the gradient."""
    files = {}
    for name, extra in (("plain", []), ("room", ["--field-gradient", "8"])):
        out = tmp_path / f"{name}.mcap"
        result = runner.invoke(cli, ["simulate", "--motion", "joint", "--duration", "6", "--rate", "100",
                                     "--profile", "modern", "--seed", "3", *extra, "-q", "-o", str(out)])
        assert result.exit_code == 0, result.output
        files[name] = read_mcap(out, None)
    plain, room = files["plain"], files["room"]
    assert json.loads(dict(room.metadata)["armtrack.simulate"]["field_gradient_uT_per_m"]) == 8.0
    assert json.loads(dict(plain.metadata)["armtrack.simulate"]["field_gradient_uT_per_m"]) == 0.0
    for seg in ("upper_arm", "forearm"):
        np.testing.assert_array_equal(room.topic(f"/{seg}/imu")["angular_velocity"],
                                      plain.topic(f"/{seg}/imu")["angular_velocity"])
        change = np.abs(room.topic(f"/{seg}/mag")["magnetic_field"] - plain.topic(f"/{seg}/mag")["magnetic_field"])
        assert 0.1e-6 < change.max() < 8e-6  # an arm's sensors stay within a metre of where they start


def test_heading_and_arm_file(tmp_path, runner, cli):
    from armtrack.arm import ArmGeometry

    arm = tmp_path / "arm.json"
    arm.write_text(ArmGeometry(upper_arm_length=0.32, forearm_length=0.25, heading=0.5).to_json())
    out = tmp_path / "a.mcap"
    result = runner.invoke(cli, ["simulate", "--motion", "static", "--duration", "2", "--arm", str(arm),
                                 "-q", "-o", str(out)])
    assert result.exit_code == 0, result.output
    rec = read_mcap(out, ["/truth/arm/elbow"])
    elbow = rec.topic("/truth/arm/elbow")["point"][0]
    assert abs(np.linalg.norm(elbow) - 0.32) < 1e-12
    assert json.loads(rec.attachment("arm.json").data)["heading"] == 0.5
    bad = tmp_path / "bad.json"
    bad.write_text('{"upper_arm_length": 0.3, "bogus": 1}')
    result = runner.invoke(cli, ["simulate", "--arm", str(bad), "-o", str(tmp_path / "b.mcap")])
    assert result.exit_code == 1
    assert result.stderr.startswith("Error: arm.json: unknown keys bogus; known keys: ")
