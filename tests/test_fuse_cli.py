"""armtrack fuse and armtrack evaluate on simulated and real files."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from armtrack.formats.mcap.reader import read_mcap
from conftest import SAMPLE, simulate_to


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuse")
    return (d, *simulate_to(d, "--motion", "fast", "--duration", "40", "--seed", "1"))


def test_fuse_compensated_and_not(simulated, runner, cli):
    d, sim, cal = simulated
    out = d / "fused.mcap"
    result = runner.invoke(cli, ["fuse", str(sim), "--cal", str(cal), "-o", str(out)])
    assert result.exit_code == 0, result.output
    lines = result.stderr.splitlines()
    assert lines[0].startswith("forearm: 4000 samples, compensated; peak |epsilon| raw ")
    rec = read_mcap(out, None)
    for seg in ("upper_arm", "forearm"):
        assert f"/{seg}/orientation/uncompensated" in rec.topics
        fusion = rec.topic(f"/{seg}/fusion")
        assert np.nanmax(np.abs(fusion["epsilon_compensated"])) / 9.80665 <= 0.05  # the paper: 0.1 g
        assert np.nanmax(np.abs(fusion["epsilon_raw"])) / 9.80665 > 0.5
    # inputs are copied through, with a provenance record for the stage
    assert "/truth/arm/wrist" in rec.topics
    assert [m["stage"] for m in rec.metadata_records("armtrack.provenance")] == ["simulate", "fuse"]
    ev = runner.invoke(cli, ["evaluate", str(out), "--json"])
    assert ev.exit_code == 0, ev.output
    errors = json.loads(ev.stdout)
    assert errors["/upper_arm/orientation"]["total_rmse_deg"] <= 1.0  # the accuracy targets
    assert errors["/forearm/orientation"]["total_rmse_deg"] <= 1.5
    # what compensation gains over the baseline, a plain IMU filter's tilt (FusionSettings.uncompensated):
    # measured 0.21 against 0.94 deg (upper arm) and 0.30 against 1.23 deg (forearm)
    for seg in ("upper_arm", "forearm"):
        assert errors[f"/{seg}/orientation/uncompensated"]["total_rmse_deg"] > 3 * errors[f"/{seg}/orientation"][
            "total_rmse_deg"]


def test_fuse_a_single_broad_imu(tmp_path, runner, cli):
    out = tmp_path / "f.mcap"
    result = runner.invoke(cli, ["fuse", str(SAMPLE), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert result.stderr.startswith("forearm: 21429 samples, single IMU, no lever arm known; peak |epsilon| raw ")
    ev = runner.invoke(cli, ["evaluate", str(out)])
    line = [ln for ln in ev.stdout.splitlines() if ln.startswith("/forearm/orientation")][0]
    assert float(line.split()[1]) < 2.6


@pytest.mark.parametrize("rate, wobble, incl_limit, bias_limit", [(100, 0, 1.2, 0.5), (40, 8, 1.5, 1.2)])
def test_two_arm_sensors_without_arm_json(tmp_path, runner, cli, rate, wobble, incl_limit, bias_limit):
    """Two raw sensors on an arm, no lever arms known (FusionSettings.free_arm): the forearm's
    inclination (up to ~700 deg/s) beats VQF 6D's on the same samples, and its gyro-bias estimate
    does not run away in fast motion. Measured (joint, 60 s, modern, seed 1, raw, 6-axis): 100 Hz
    forearm inclination 0.99 deg, VQF 1.47, bias error after 10 s at most 0.28 deg/s (its start
    0.51); 40 Hz with 8 deg of wobble 1.34 against 2.00 deg, at most 0.87 deg/s. With the hand-held
    settings (FusionSettings.free_imu) these read 2.77 and 5.17 deg, 2.96 and 4.75 deg/s."""
    sim, _ = simulate_to(tmp_path, "--motion", "joint", "--duration", "60", "--rate", str(rate), "--profile", "modern",
                         "--seed", "1", "--joint", "elbow", "--mounts", "random", "--geometry", "unknown",
                         "--wobble", str(wobble), "--six-axis")
    out = tmp_path / "fused.mcap"
    result = runner.invoke(cli, ["fuse", str(sim), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert re.search(r"^forearm: \d+ samples, arm segment, no lever arm known;", result.stderr, re.M)
    from armtrack.metrics import evaluate_orientation

    rec = read_mcap(out, None)
    truth = json.loads(rec.attachment("truth_calibration.json").data.decode())["segments"]
    est, true = rec.topic("/forearm/orientation"), rec.topic("/truth/forearm/orientation")
    incl = evaluate_orientation(est.t, est["quaternion"], true.t, true["quaternion"]).inclination_rmse_deg
    assert incl < incl_limit
    fusion = rec.topic("/forearm/fusion")
    late = fusion.t >= fusion.t[0] + 10e9
    bias_error = np.degrees(np.linalg.norm(fusion["gyro_bias"][late] - truth["forearm"]["gyroscope"]["bias"], axis=1))
    assert bias_error.max() < bias_limit
    vqf = pytest.importorskip("vqf")
    imu = rec.topic("/forearm/imu")
    q = vqf.VQF(float(np.median(np.diff(imu.t))) / 1e9).updateBatch(
        np.ascontiguousarray(imu["angular_velocity"]), np.ascontiguousarray(imu["linear_acceleration"]))["quat6D"]
    assert incl <= 1.1 * evaluate_orientation(imu.t, q, true.t, true["quaternion"]).inclination_rmse_deg


def test_fuse_bad_inputs(tmp_path, runner, cli, recording):
    path, _ = recording
    bad_cal = tmp_path / "cal.json"
    bad_cal.write_text("{nope")
    r = runner.invoke(cli, ["fuse", str(path), "--cal", str(bad_cal), "-o", str(tmp_path / "o.mcap")])
    assert r.exit_code == 1 and r.stderr.startswith(f"Error: {bad_cal} is not valid JSON")
    no_imu = tmp_path / "truth_only.mcap"
    from armtrack.formats.mcap.writer import McapWriter

    with open(no_imu, "wb") as f:
        w = McapWriter(f)
        w.write_topic("/truth/arm/elbow", "geometry_msgs/msg/PointStamped",
                      {"t": np.arange(3), "point": np.zeros((3, 3))}, frame_id="world")
        w.finish()
    r = runner.invoke(cli, ["fuse", str(no_imu), "-o", str(tmp_path / "o.mcap")])
    assert r.exit_code == 1
    assert r.stderr == (f"Error: {no_imu} has no IMU topic armtrack can map to a segment; it has no "
                        f"sensor_msgs/msg/Imu topic (it has: /truth/arm/elbow)\n")
    r = runner.invoke(cli, ["evaluate", str(path)])
    assert r.exit_code == 1 and "has no orientation topic with a /truth/<segment>/orientation twin" in r.stderr
    assert not (tmp_path / "o.mcap").exists()


def _imu_with_stamps(path, t):
    from armtrack.formats.mcap.writer import McapWriter

    rng = np.random.default_rng(5)
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.write_topic("/forearm/imu", "sensor_msgs/msg/Imu",
                      {"t": t, "angular_velocity": rng.normal(0, 0.01, (len(t), 3)),
                       "linear_acceleration": np.tile([0, 0, 9.81], (len(t), 1))}, frame_id="forearm",
                      log_time=np.sort(t))
        w.finish()


def test_fuse_sorts_stamps_slightly_out_of_order_and_logs_it(tmp_path, runner, cli):
    t = np.arange(200, dtype=np.int64) * 10_000_000
    t[50], t[51] = t[51], t[50]
    _imu_with_stamps(tmp_path / "swapped.mcap", t)
    r = runner.invoke(cli, ["fuse", str(tmp_path / "swapped.mcap"), "-o", str(tmp_path / "o.mcap")])
    assert r.exit_code == 0, r.stderr
    rec = read_mcap(tmp_path / "o.mcap", ["/forearm/orientation", "/armtrack/log"])
    assert (np.diff(rec.topic("/forearm/orientation").t) > 0).all() and len(rec.topic("/forearm/orientation")) == 200
    log = rec.topic("/armtrack/log")
    assert len(log) == 1
    assert log.strings["msg"] == "/forearm/imu: 2 samples arrived out of order and were put in time order"


def test_fuse_rejects_a_clock_that_jumped_back(tmp_path, runner, cli):
    t = np.arange(200, dtype=np.int64) * 10_000_000
    t[120:] -= 1_000_000_000  # the clock jumped back 1 s at sample 120
    _imu_with_stamps(tmp_path / "back.mcap", t)
    r = runner.invoke(cli, ["fuse", str(tmp_path / "back.mcap"), "-o", str(tmp_path / "o.mcap")])
    assert r.exit_code == 1
    assert r.stderr == ("Error: /forearm/imu: stamp 120 (0.200000 s) goes back 0.990000 s, further than reordering "
                        "a few samples can explain (a clock that jumped back); fix the recording's clock before "
                        "using it\n")
    assert not (tmp_path / "o.mcap").exists()


def test_copy_through_is_exact_and_valid(simulated, runner, cli):
    """Input chunks are copied verbatim: every input message is in the output, byte for byte,
    and the file passes the mcap library's reader with CRC validation and its indexes."""
    from mcap.reader import make_reader

    d, sim, cal = simulated
    out = d / "fused2.mcap"
    assert runner.invoke(cli, ["fuse", str(sim), "--cal", str(cal), "--compensation", "on", "-q",
                               "-o", str(out)]).exit_code == 0
    a = read_mcap(sim, (), raw=True)
    b = read_mcap(out, (), raw=True)
    for topic, block in a.raw.items():
        other = b.raw[topic]
        assert len(other) == len(block)
        assert other.data.tobytes() == block.data.tobytes()
        np.testing.assert_array_equal(other.log_time, block.log_time)
    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        counts = {}
        for _, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        assert sum(summary.statistics.channel_message_counts.values()) == sum(counts.values())
        assert counts["/truth/arm/wrist"] == 4000 and counts["/forearm/orientation"] == 4000
        window = list(reader.iter_messages(topics=["/forearm/imu"], starting_at=10**9, ending_before=2 * 10**9))
        assert len(window) == 100 and all(10**9 <= m.log_time < 2 * 10**9 for _, _, m in window)


def test_refusing_a_fused_file_replaces_its_topics(simulated, runner, cli, tmp_path):
    d, sim, cal = simulated
    first = tmp_path / "f1.mcap"
    second = tmp_path / "f2.mcap"
    assert runner.invoke(cli, ["fuse", str(sim), "--cal", str(cal), "-q", "-o", str(first)]).exit_code == 0
    r = runner.invoke(cli, ["fuse", str(first), "--cal", str(cal), "--compensation", "on", "-q", "-o", str(second)])
    assert r.exit_code == 0, r.output
    rec = read_mcap(second, ())
    assert rec.message_counts["/forearm/orientation"] == 4000  # replaced, not duplicated
    assert rec.message_counts["/forearm/orientation/uncompensated"] == 4000  # from the first run
    assert [m["stage"] for m in rec.metadata_records("armtrack.provenance")] == ["simulate", "fuse", "fuse"]


def test_fuse_from_stdin_to_stdout(simulated):
    import subprocess

    d, sim, cal = simulated
    with open(sim, "rb") as f:
        out = subprocess.run(["armtrack", "fuse", "-", "--cal", str(cal), "-q", "-o", "-"], stdin=f,
                             capture_output=True, check=True)
    p = d / "piped.mcap"
    p.write_bytes(out.stdout)
    rec = read_mcap(p, ["/upper_arm/orientation"])
    assert len(rec.topic("/upper_arm/orientation")) == 4000


def test_paper_filter_option(simulated, runner, cli, tmp_path):
    d, sim, cal = simulated
    out = tmp_path / "paper.mcap"
    r = runner.invoke(cli, ["fuse", str(sim), "--cal", str(cal), "--filter", "paper", "--compensation", "on",
                            "-q", "-o", str(out)])
    assert r.exit_code == 0, r.output
    rec = read_mcap(out, ())
    args = json.loads(rec.metadata_records("armtrack.provenance")[-1]["arguments"])
    assert args["filter"] == "paper"
    ev = json.loads(runner.invoke(cli, ["evaluate", str(out), "--json"]).stdout)
    assert ev["/upper_arm/orientation"]["total_rmse_deg"] <= 1.0


# --- a magnetometer that looks uncalibrated (--magnetometer auto|use|ignore) -----------------------------

UNCALIBRATED = re.compile(
    r"Warning: (upper_arm|forearm): the magnetometer looks uncalibrated: its norm varies (\d+)-(\d+) uT with the "
    r"orientation, as a hard iron of about (\d+) uT( and soft iron stretching one axis \d\.\d\dx)? makes it: heading "
    r"errors up to ~(\d+) deg; fused without it \(6-axis: the heading drifts with the gyro\)\. To use it, calibrate "
    r"it \(armtrack calibrate fit on a recording with a calibration motion, then fuse with --cal cal\.json\), or fuse "
    r"with --magnetometer use to take it as it is")
UNCHECKED = re.compile(
    r"Warning: (upper_arm|forearm): the magnetometer's calibration could not be checked: the sensor turned through "
    r"(\d+)% of the directions \(15% needed to tell a hard iron from the field\); its field is used as it is\. If the "
    r"heading matters, calibrate it \(armtrack calibrate fit on a recording with a calibration motion, then fuse with "
    r"--cal cal\.json\), or fuse with --magnetometer ignore")


@pytest.fixture(scope="module")
def raw_paper(tmp_path_factory):
    """The paper profile's session (its calibration tumble turns both sensors), never calibrated."""
    d = tmp_path_factory.mktemp("magnetometer")
    return (d, *simulate_to(d, "--motion", "session", "--duration", "60", "--profile", "paper", "--seed", "1"))


def _mag_used(path) -> dict[str, bool]:
    rec = read_mcap(path, ["/upper_arm/fusion", "/forearm/fusion"])
    return {seg: bool((rec.topic(f"/{seg}/fusion")["flags"] & 2).any()) for seg in ("upper_arm", "forearm")}


def test_an_uncalibrated_magnetometer_is_left_out_and_said_so(raw_paper, runner, cli):
    d, sim, cal = raw_paper
    out = d / "auto.mcap"
    r = runner.invoke(cli, ["fuse", str(sim), "-o", str(out)])
    assert r.exit_code == 0, r.output
    lines = r.stderr.splitlines()
    warned = {m.group(1): m for m in map(UNCALIBRATED.fullmatch, lines) if m}
    assert sorted(warned) == ["forearm", "upper_arm"], r.stderr
    assert "fused without the magnetometer: 2 of 2 segments (forearm, upper_arm)" in lines
    truth = json.loads(cal.read_text())["segments"]
    for seg, m in warned.items():  # the evidence, against the simulator's hard iron
        true_iron = np.linalg.norm(truth[seg]["magnetometer"]["hard_iron"]) * 1e6
        assert abs(int(m.group(4)) - true_iron) <= 2.0, (seg, m.group(4), true_iron)
        assert int(m.group(2)) < 49.5 < int(m.group(3))  # the norm straddles the true field's
    assert _mag_used(out) == {"upper_arm": False, "forearm": False}
    # without the fields the segments' headings are not one world's: the forearm is the baseline
    assert lines[0].startswith("forearm: 9602 samples, not compensated (the elbow's term needs both segments' "
                               "headings in the field's world; one was fused without its field); peak |epsilon| raw ")
    both = read_mcap(out, ["/forearm/orientation", "/forearm/orientation/uncompensated"])
    assert np.array_equal(both.topic("/forearm/orientation")["quaternion"],
                          both.topic("/forearm/orientation/uncompensated")["quaternion"])
    # the file says the same: a warning per segment in /armtrack/log, and the magnetometer record
    rec = read_mcap(out, ["/armtrack/log", "/upper_arm/mag"])
    log = rec.topic("/armtrack/log")
    texts = [f"Warning: {m}" for m in np.atleast_1d(log.strings["msg"])]
    assert sorted(texts) == sorted(m.group(0) for m in warned.values())
    assert set(log.t.tolist()) == {int(rec.topic("/upper_arm/mag").t[0])}  # at the first field sample
    assert set(np.asarray(log["level"]).tolist()) == {30} and set(np.atleast_1d(log.strings["name"])) == {"armtrack.fuse"}
    record = rec.metadata_records("armtrack.magnetometer")[0]
    for seg in ("upper_arm", "forearm"):
        entry = json.loads(record[seg])
        assert entry["used"] is False and entry["verdict"] == "uncalibrated" and entry["mode"] == "auto"
        assert entry["heading_error_deg"] == pytest.approx(int(warned[seg].group(6)), abs=0.5)
    assert json.loads(rec.metadata_records("armtrack.provenance")[-1]["arguments"])["magnetometer"] == "auto"


def test_a_calibrated_magnetometer_is_kept(raw_paper, runner, cli):
    d, sim, cal = raw_paper
    auto, use = d / "cal_auto.mcap", d / "cal_use.mcap"
    r = runner.invoke(cli, ["fuse", str(sim), "--cal", str(cal), "-o", str(auto)])
    assert r.exit_code == 0, r.output
    assert "Warning" not in r.stderr and r.stderr.count("magnetometer used (the field looks calibrated)") == 2
    assert runner.invoke(cli, ["fuse", str(sim), "--cal", str(cal), "--magnetometer", "use", "-o", str(use)]).exit_code == 0
    a, u = read_mcap(auto, None), read_mcap(use, None)
    for seg in ("upper_arm", "forearm"):  # as it always was
        assert np.array_equal(a.topic(f"/{seg}/orientation")["quaternion"], u.topic(f"/{seg}/orientation")["quaternion"])
        entry = json.loads(a.metadata_records("armtrack.magnetometer")[0][seg])
        assert entry["used"] and entry["verdict"] == "calibrated" and entry["field_corrected"]
    assert "/armtrack/log" not in a.topics


def test_use_and_ignore(raw_paper, runner, cli):
    d, sim, _ = raw_paper
    use, ignore = d / "use.mcap", d / "ignore.mcap"
    r = runner.invoke(cli, ["fuse", str(sim), "--magnetometer", "use", "-o", str(use)])
    assert r.exit_code == 0 and "Warning" not in r.stderr, r.output
    assert _mag_used(use) == {"upper_arm": True, "forearm": True}
    r = runner.invoke(cli, ["fuse", str(sim), "--magnetometer", "ignore", "-o", str(ignore)])
    assert r.exit_code == 0 and "Warning" not in r.stderr, r.output
    assert _mag_used(ignore) == {"upper_arm": False, "forearm": False}
    entry = json.loads(read_mcap(ignore, ()).metadata_records("armtrack.magnetometer")[0]["forearm"])
    assert entry == {"mode": "ignore", "used": False, "reason": "--magnetometer ignore", "field_corrected": False}
    # auto left the uncalibrated field out: what ignore gives
    auto = d / "auto_again.mcap"
    assert runner.invoke(cli, ["fuse", str(sim), "-o", str(auto)]).exit_code == 0
    assert np.array_equal(read_mcap(auto, ["/forearm/orientation"]).topic("/forearm/orientation")["quaternion"],
                          read_mcap(ignore, ["/forearm/orientation"]).topic("/forearm/orientation")["quaternion"])
    r = runner.invoke(cli, ["fuse", str(sim), "--magnetometer", "sometimes", "-o", str(d / "x.mcap")])
    assert r.exit_code == 2 and "sometimes" in r.stderr


def test_too_little_rotation_cannot_be_checked(tmp_path, runner, cli):
    sim, out, use = tmp_path / "swing.mcap", tmp_path / "f.mcap", tmp_path / "u.mcap"
    r = runner.invoke(cli, ["simulate", "--motion", "swing", "--duration", "20", "--profile", "paper", "--seed", "1",
                            "-q", "-o", str(sim)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["fuse", str(sim), "-o", str(out)])
    assert r.exit_code == 0, r.output
    unchecked = [m for m in map(UNCHECKED.fullmatch, r.stderr.splitlines()) if m]
    assert sorted(m.group(1) for m in unchecked) == ["forearm", "upper_arm"], r.stderr
    assert all(int(m.group(2)) < 15 for m in unchecked)
    assert _mag_used(out) == {"upper_arm": True, "forearm": True}  # used as it is, as --magnetometer use
    assert runner.invoke(cli, ["fuse", str(sim), "--magnetometer", "use", "-o", str(use)]).exit_code == 0
    assert np.array_equal(read_mcap(out, ["/upper_arm/orientation"]).topic("/upper_arm/orientation")["quaternion"],
                          read_mcap(use, ["/upper_arm/orientation"]).topic("/upper_arm/orientation")["quaternion"])
    entry = json.loads(read_mcap(out, ()).metadata_records("armtrack.magnetometer")[0]["upper_arm"])
    assert entry["verdict"] == "unchecked" and entry["used"] and entry["reason"] == "the calibration could not be checked"
