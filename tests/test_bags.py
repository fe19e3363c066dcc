"""ROS 2 bags from the field, written by rosbags: every storage, split and compression, through
info -> fuse -> evaluate against a motion-capture reference with a known time offset and known
frame rotations; drivers' units; the device's own fusion; messy clocks; and each bad case's
one Error line."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

from armtrack.formats.mcap.reader import read_mcap
from armtrack.quaternion import quaternion_conjugate, quaternion_multiply, rotation_angle
from ros_bags import BODY, WORLD, excerpt, write_bag
from test_bad_input import run_fails

pytest.importorskip("rosbags")

TAU_S = 0.0373  # the mocap's clock ahead of the IMU's
SAMPLE_S = 1 / 285.714  # one IMU sample
VARIANTS = {
    "mcap": dict(storage="mcap"),
    "mcap-split": dict(storage="mcap", split=True),
    "mcap-message-zstd": dict(storage="mcap", compression="message"),
    "mcap-file-zstd": dict(storage="mcap", compression="file"),
    "sqlite3": dict(storage="sqlite3"),
    "sqlite3-split": dict(storage="sqlite3", split=True),
    "sqlite3-message-zstd": dict(storage="sqlite3", compression="message"),
    "sqlite3-file-zstd": dict(storage="sqlite3", compression="file"),
}


def _angle_deg(p, q) -> float:
    return float(np.degrees(rotation_angle(quaternion_multiply(quaternion_conjugate(np.asarray(p)), np.asarray(q)))))


def _evaluate(runner, cli, fused, *truth):
    args = ["evaluate", str(fused), "--json"] + [a for t in truth for a in ("--truth", t)]
    r = runner.invoke(cli, args)
    assert r.exit_code == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def own_alignment(tmp_path_factory):
    """The excerpt's own reference, untouched (no offset, identity rotations): BROAD's optical
    reference is itself a few ms off the gyro and a fraction of a degree off its frames, and
    the injected constants add to that."""
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    d = tmp_path_factory.mktemp("own")
    bag = write_bag(d / "own", world=np.r_[1.0, 0, 0, 0], body=np.r_[1.0, 0, 0, 0])
    runner = CliRunner()
    assert runner.invoke(cli, ["fuse", str(bag), "-o", str(d / "f.mcap"), "-q"]).exit_code == 0
    return _evaluate(runner, cli, d / "f.mcap", "imu=/mocap/imu_pose")["alignment"]["/imu/orientation"]


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_bag_info_fuse_evaluate_recovers_offset_and_rotations(tmp_path, runner, cli, own_alignment, variant):
    bag = write_bag(tmp_path / "bag", tau_s=TAU_S, **VARIANTS[variant])
    r = runner.invoke(cli, ["info", str(bag)])
    assert r.exit_code == 0, r.stderr
    split = "split" in variant
    assert "Storage id:        " + VARIANTS[variant]["storage"] in r.stdout
    assert "Messages:          20000" in r.stdout
    assert "Topic information: Topic: /imu/data_raw | Type: sensor_msgs/msg/Imu | Count: 8000 | " \
           "Serialization Format: cdr" in r.stdout
    assert r.stdout.count(".db3" if "sqlite3" in variant else ".mcap") >= (2 if split else 1)
    assert "  imu = /imu/data_raw + /imu/mag (gyro rad/s, accel m/s^2, mag T)" in r.stdout
    assert "/imu/data_raw    sensor_msgs/msg/Imu                8000 msgs     285.71 Hz" in r.stdout

    fused = tmp_path / "fused.mcap"
    r = runner.invoke(cli, ["fuse", str(bag), "-o", str(fused)])
    assert r.exit_code == 0, r.stderr
    assert r.stderr.splitlines()[-1].startswith("imu: 8000 samples, single IMU")
    a = _evaluate(runner, cli, fused, "imu=/mocap/imu_pose")["alignment"]["/imu/orientation"]
    assert a["offset_determined"] and a["body_determined"] and a["world_determined"]
    # the offset: the injected one, on top of the excerpt's own, within one sample
    assert abs(a["offset_ms"] - own_alignment["offset_ms"] - TAU_S * 1e3) < SAMPLE_S * 1e3
    # the rotations: q_ref = WORLD (x) (A0 (x) q (x) B0) (x) BODY
    assert _angle_deg(a["mocap_from_world"], quaternion_multiply(WORLD, own_alignment["mocap_from_world"])) < 0.5
    assert _angle_deg(a["sensor_from_marker"], quaternion_multiply(own_alignment["sensor_from_marker"], BODY)) < 0.5


def test_the_recovered_constants_against_the_injected_ones_alone(own_alignment, tmp_path, runner, cli):
    """The excerpt's own constants are small: the injected ones come back within 1.5 samples and 0.6 deg."""
    assert abs(own_alignment["offset_ms"]) < 1.5 * SAMPLE_S * 1e3
    bag = write_bag(tmp_path / "bag", tau_s=TAU_S)
    runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"])
    a = _evaluate(runner, cli, tmp_path / "f.mcap", "imu=/mocap/imu_pose")["alignment"]["/imu/orientation"]
    assert abs(a["offset_ms"] - TAU_S * 1e3) < 1.5 * SAMPLE_S * 1e3
    assert _angle_deg(a["mocap_from_world"], WORLD) < 0.6 and _angle_deg(a["sensor_from_marker"], BODY) < 0.6


def test_the_fused_bag_is_read_back_by_rosbags(tmp_path, runner, cli):
    """Every message of the output, the bag's own topics and armtrack's, decodes with rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader

    bag = write_bag(tmp_path / "bag", storage="sqlite3")
    fused = tmp_path / "fused.mcap"
    assert runner.invoke(cli, ["fuse", str(bag), "-o", str(fused), "-q"]).exit_code == 0
    counts: dict[str, int] = {}
    with AnyReader([fused]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts == {"/imu/data_raw": 8000, "/imu/mag": 8000, "/mocap/imu_pose": 4000, "/imu/orientation": 8000,
                      "/imu/fusion": 8000}
    rec = read_mcap(fused, ())
    segments = rec.metadata_records("armtrack.segments")
    assert len(segments) == 1 and json.loads(segments[0]["imu"])["imu"] == "/imu/data_raw"
    assert not rec.metadata_records("rosbag2")  # the bag's storage record describes the bag, not this file


@pytest.mark.parametrize("ref_type, truth", [
    ("tf2_msgs/msg/TFMessage", "imu=/tf:imu_body"),
    ("geometry_msgs/msg/TransformStamped", "imu=/vicon/imu_body"),
    ("geometry_msgs/msg/QuaternionStamped", "imu=/vicon/imu_body"),
    ("nav_msgs/msg/Odometry", "imu=/vicon/imu_body"),
])
def test_every_reference_type(tmp_path, runner, cli, ref_type, truth, own_alignment):
    topic = "/tf" if ref_type.startswith("tf2") else "/vicon/imu_body"
    bag = write_bag(tmp_path / "bag", tau_s=TAU_S, ref_type=ref_type, ref_topic=topic)
    assert runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"]).exit_code == 0
    a = _evaluate(runner, cli, tmp_path / "f.mcap", truth)["alignment"]["/imu/orientation"]
    assert abs(a["offset_ms"] - own_alignment["offset_ms"] - TAU_S * 1e3) < SAMPLE_S * 1e3
    assert _angle_deg(a["sensor_from_marker"], quaternion_multiply(own_alignment["sensor_from_marker"], BODY)) < 0.5


def test_evaluate_prints_the_alignment_then_the_metric(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", tau_s=TAU_S)
    runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"])
    r = runner.invoke(cli, ["evaluate", str(tmp_path / "f.mcap"), "--truth", "imu=/mocap/imu_pose"])
    assert r.exit_code == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "imu: reference /mocap/imu_pose (PoseStamped, 4000 samples)"
    assert lines[1].startswith("  time offset +33.") and lines[1].endswith(")")
    assert lines[2].startswith("  sensor from marker body: 25.")
    head = "  /imu/orientation: mocap world from estimate's world "
    assert lines[3].startswith(head)
    assert abs(float(lines[3][len(head):].split()[0]) - 35.0) < 0.5  # WORLD turns by 35 deg
    assert lines[4].startswith("topic ")
    total = float(lines[5].split()[1])
    assert lines[5].startswith("/imu/orientation ") and total < 2.0


def test_too_little_rotation_is_said(tmp_path, runner, cli):
    """The excerpt's first seconds: the sensor lies still, which determines neither offset nor body rotation."""
    bag = write_bag(tmp_path / "bag", window=(0, 3000))
    runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"])
    r = runner.invoke(cli, ["evaluate", str(tmp_path / "f.mcap"), "--truth", "imu=/mocap/imu_pose"])
    assert r.exit_code == 0, r.stderr
    assert "time offset +0.00 ms" in r.stdout and r.stdout.count(": NOT DETERMINED") == 3
    assert "  warning: the body rotation cannot be determined: the sensor hardly turned" in r.stdout


@pytest.mark.parametrize("scales, units", [
    (dict(gyro_scale=180 / np.pi), "gyro deg/s, accel m/s^2, mag T"),
    (dict(accel_scale=1 / 9.80665, mag_scale=1e4), "gyro rad/s, accel g, mag gauss"),
    (dict(mag_scale=1e6), "gyro rad/s, accel m/s^2, mag uT"),
])
def test_drivers_units_are_told_from_the_data(tmp_path, runner, cli, scales, units):
    si = write_bag(tmp_path / "si")
    other = write_bag(tmp_path / "other", **scales)
    r = runner.invoke(cli, ["info", str(other)])
    assert f"  imu = /imu/data_raw + /imu/mag ({units})" in r.stdout
    for name in ("si", "other"):
        assert runner.invoke(cli, ["fuse", str(tmp_path / name), "-o", str(tmp_path / f"{name}.mcap"), "-q"]).exit_code == 0
    q_si = read_mcap(tmp_path / "si.mcap", ["/imu/orientation"]).topic("/imu/orientation")["quaternion"]
    q_other = read_mcap(tmp_path / "other.mcap", ["/imu/orientation"]).topic("/imu/orientation")["quaternion"]
    assert np.degrees(rotation_angle(quaternion_multiply(quaternion_conjugate(q_si), q_other))).max() < 1e-6
    assert si.exists()


def test_segment_option_maps_any_topic_names_and_is_kept(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", imu_topic="/sensors/left_wrist/imu_raw", mag_topic="/magnetometer")
    r = runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q",
                            "--segment", "forearm=/sensors/left_wrist/imu_raw,/magnetometer"])
    assert r.exit_code == 0, r.stderr
    rec = read_mcap(tmp_path / "f.mcap", ())
    assert "/forearm/orientation" in rec.channels
    (prov,) = [p for p in rec.metadata_records("armtrack.provenance") if p["stage"] == "fuse"]
    assert json.loads(prov["arguments"])["segment"] == ["forearm=/sensors/left_wrist/imu_raw,/magnetometer"]
    assert json.loads(rec.metadata_records("armtrack.segments")[0]["forearm"])["mag"] == "/magnetometer"
    # the next stage finds the mapping in the file
    r = runner.invoke(cli, ["evaluate", str(tmp_path / "f.mcap"), "--truth", "forearm=/mocap/imu_pose", "--json"])
    assert r.exit_code == 0, r.stderr
    assert json.loads(r.stdout)["/forearm/orientation"]["total_rmse_deg"] < 2.0
    # a driver's layout without the option: the Imu topic alone, its namespace's name
    r = runner.invoke(cli, ["info", str(bag)])
    assert "  left_wrist = /sensors/left_wrist/imu_raw (no magnetometer) (gyro rad/s, accel m/s^2)" in r.stdout


def test_the_devices_own_fusion_is_kept_and_scored(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", device_orientation=True, imu_topic="/imu/data", tau_s=TAU_S)
    assert runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"]).exit_code == 0
    device = read_mcap(tmp_path / "f.mcap", ["/imu/orientation/device"]).topic("/imu/orientation/device")
    truth = excerpt()["truth"]
    have = np.isfinite(truth).all(axis=1)
    assert len(device) == 8000 and np.array_equal(device["quaternion"][have], truth[have])
    d = _evaluate(runner, cli, tmp_path / "f.mcap", "imu=/mocap/imu_pose")
    # the device's "fusion" here is BROAD's reference on the IMU's clock: its world is the reference's
    # exactly, and what it scores is that reference's own lag behind the gyro (about 4 ms, at speed)
    a = d["alignment"]["/imu/orientation/device"]
    assert _angle_deg(a["mocap_from_world"], WORLD) < 0.2
    assert 0.5 < d["/imu/orientation/device"]["total_rmse_deg"] < 3.0
    assert 0.3 < d["/imu/orientation"]["total_rmse_deg"] < 2.0


def test_a_logger_that_repeats_samples(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", repeat_every=3)
    r = runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"])
    assert r.exit_code == 0, r.stderr
    rec = read_mcap(tmp_path / "f.mcap", ["/armtrack/log", "/imu/orientation"])
    assert rec.topic("/armtrack/log").strings["msg"] == \
        "/imu/data_raw: 2667 exact repeats (same stamp, same values) dropped"
    assert len(rec.topic("/imu/orientation")) == 8000
    assert rec.message_counts["/imu/data_raw"] == 10667  # what was recorded is carried through, repeats and all


def test_report_on_a_field_recording(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", tau_s=TAU_S)
    runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"])
    r = runner.invoke(cli, ["report", str(tmp_path / "f.mcap"), "-o", str(tmp_path / "report"),
                            "--truth", "imu=/mocap/imu_pose"])
    assert r.exit_code == 0, r.stderr
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary["segments"]["imu"]["orientation_fused_rmse_deg"] < 2.0
    assert abs(summary["alignment"]["/imu/orientation"]["offset_ms"] - 33.1) < 3.5
    assert {p.name for p in (tmp_path / "report").glob("*.png")} >= {"epsilon_imu.png", "attitude_imu.png",
                                                                     "orientation_error_imu.png"}


# --- bad cases: one Error line each ---------------------------------------------------------------


def test_unknown_units(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", accel_scale=50.0)
    line = run_fails(runner, cli, ["fuse", str(bag), "-o", str(tmp_path / "o.mcap")], tmp_path, "typical norm")
    assert line == ("Error: /imu/data_raw and /imu/mag: the accelerometer's typical norm is 492.1, which is gravity "
                    "in none of m/s^2, g, mg: check the topic, or pick another with --segment NAME=IMU_TOPIC,MAG_TOPIC")


def test_no_mapping_possible(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag")
    line = run_fails(runner, cli, ["fuse", str(bag), "-o", str(tmp_path / "o.mcap"), "--segment",
                                   "forearm=/imu/data"], tmp_path, "--segment forearm:")
    assert line == (f"Error: --segment forearm: {bag} has no topic /imu/data; Imu topics: /imu/data_raw; "
                    f"MagneticField topics: /imu/mag; pick them with --segment NAME=IMU_TOPIC,MAG_TOPIC")
    line = run_fails(runner, cli, ["fuse", str(bag), "-o", str(tmp_path / "o.mcap"), "--segment",
                                   "forearm=/mocap/imu_pose"], tmp_path, "--segment forearm:")
    assert line == "Error: --segment forearm: /mocap/imu_pose is geometry_msgs/msg/PoseStamped, not sensor_msgs/msg/Imu"


def test_unsupported_mocap_type(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", ref_type="geometry_msgs/msg/PointStamped", ref_topic="/mocap/imu_point")
    runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"])
    line = run_fails(runner, cli, ["evaluate", str(tmp_path / "f.mcap"), "--truth", "imu=/mocap/imu_point"], tmp_path,
                     "--truth imu: /mocap/imu_point is geometry_msgs/msg/PointStamped, which holds no reference")
    assert "or tf2_msgs/msg/TFMessage by child frame" in line


def test_tf_without_a_child_frame(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", ref_type="tf2_msgs/msg/TFMessage", ref_topic="/tf")
    runner.invoke(cli, ["fuse", str(bag), "-o", str(tmp_path / "f.mcap"), "-q"])
    line = run_fails(runner, cli, ["evaluate", str(tmp_path / "f.mcap"), "--truth", "imu=/tf"], tmp_path,
                     "name the child frame")
    assert line.endswith("imu=/tf:CHILD_FRAME (it has: imu_body, table)")
    run_fails(runner, cli, ["evaluate", str(tmp_path / "f.mcap"), "--truth", "imu=/tf:hand"], tmp_path,
              "/tf has no transform to child frame 'hand' (it has: imu_body, table)")


def test_db3_without_the_topics_table(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", storage="sqlite3")
    db = next(bag.glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("DROP TABLE topics")
    con.commit()
    con.close()
    for args in (["info", str(bag)], ["fuse", str(bag), "-o", str(tmp_path / "o.mcap")], ["info", str(db)]):
        run_fails(runner, cli, args, tmp_path, f"{db} has no 'topics' table: it is not a rosbag2 sqlite3 bag")


def test_a_bag_without_an_imu(tmp_path, runner, cli):
    bag = write_bag(tmp_path / "bag", imu_topic="/imu/data_raw", mag_topic=None)
    con_dir = tmp_path / "poses"
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    w = Writer(con_dir, version=8)
    w.open()
    c = w.add_connection("/mocap/imu_pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
    T = ts.types
    pose = T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="mocap"),
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    w.write(c, 1, ts.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped"))
    w.close()
    line = run_fails(runner, cli, ["fuse", str(con_dir), "-o", str(tmp_path / "o.mcap")], tmp_path, "no IMU topic")
    assert line == (f"Error: {con_dir} has no IMU topic armtrack can map to a segment; it has no sensor_msgs/msg/Imu "
                    f"topic (it has: /mocap/imu_pose)")
    assert bag.exists()


def test_an_arm_recorded_as_a_bag_runs_the_whole_pipeline(tmp_path, runner, cli):
    """simulate's two IMUs under a driver's names: calibrate, fuse (compensated, through the
    mapping), kinematics, export give exactly what armtrack's own file gives."""
    from ros_bags import write_arm_bag

    sim = tmp_path / "sim.mcap"
    assert runner.invoke(cli, ["simulate", "--motion", "calibration+fast", "--duration", "10", "--seed", "3", "-o",
                               str(sim), "-q"]).exit_code == 0
    arm = tmp_path / "arm.json"
    arm.write_bytes(read_mcap(sim, ()).attachment("arm.json").data)
    bag = write_arm_bag(sim, tmp_path / "bag")
    mapping = ["--segment", "upper_arm=/imu1/data_raw,/imu1/mag", "--segment", "forearm=/imu2/data_raw,/imu2/mag"]
    common = ["--arm", str(arm), "--gyro-sampling", "instant", "-q"]
    for name, src, extra in (("own", sim, []), ("bag", bag, mapping)):
        assert runner.invoke(cli, ["calibrate", "fit", str(src), "-o", str(tmp_path / f"cal_{name}.json"), "-q",
                                   *extra]).exit_code == 0
        r = runner.invoke(cli, ["fuse", str(src), "-o", str(tmp_path / f"f_{name}.mcap"), "--cal",
                                str(tmp_path / f"cal_{name}.json"), *common, *extra])
        assert r.exit_code == 0, r.stderr
        r = runner.invoke(cli, ["kinematics", str(tmp_path / f"f_{name}.mcap"), "--arm", str(arm), "-o",
                                str(tmp_path / f"k_{name}.mcap"), "-q"])
        assert r.exit_code == 0, r.stderr
    cal_own, cal_bag = (json.loads((tmp_path / f"cal_{n}.json").read_text())["segments"] for n in ("own", "bag"))
    assert cal_own == cal_bag
    topics = ["/upper_arm/orientation", "/forearm/orientation", "/forearm/orientation/uncompensated", "/arm/wrist"]
    own, via_bag = (read_mcap(tmp_path / f"k_{n}.mcap", topics) for n in ("own", "bag"))
    for topic in topics:
        a, b = own.topic(topic), via_bag.topic(topic)
        assert np.array_equal(a.t, b.t)
        for column in a.columns:
            assert np.array_equal(a[column], b[column]), (topic, column)
    r = runner.invoke(cli, ["export", str(bag), "--topic", "/forearm/imu", "-o", str(tmp_path / "fa.csv"), *mapping])
    n = read_mcap(sim, ()).message_counts["/forearm/imu"]
    assert r.exit_code == 0 and r.stderr == f"exported {n} rows of /forearm/imu\n"
