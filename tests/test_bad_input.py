"""Every input a user can get wrong gets one clear Error: line, exit status 1, no traceback,
and no output file."""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pandas as pd
import pytest

from conftest import write_two_imus


def run_fails(runner, cli, args, out_dir, expect):
    before = set(os.listdir(out_dir))
    result = runner.invoke(cli, args)
    assert result.exit_code == 1, result.output
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr
    assert expect in lines[0], lines[0]
    assert "Traceback" not in result.stderr
    assert set(os.listdir(out_dir)) == before  # no output, no temporary left behind
    return lines[0]


@pytest.fixture
def good(tmp_path):
    path = tmp_path / "good.mcap"
    write_two_imus(path, n=1000)
    return path


def test_truncated_file(good, tmp_path, runner, cli):
    data = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    line = run_fails(runner, cli, ["info", str(cut)], tmp_path, "is truncated")
    assert f"armtrack recover {cut} -o FIXED.mcap" in line
    run_fails(runner, cli, ["export", str(cut), "--topic", "/forearm/imu", "-o", str(tmp_path / "o.csv")],
              tmp_path, "is truncated")


def test_file_without_footer(good, tmp_path, runner, cli):
    """Cut exactly between records: what a recorder killed before closing leaves."""
    from armtrack.formats.mcap.reader import read_mcap

    rec = read_mcap(good, ())
    data = good.read_bytes()
    # find the DataEnd record: everything before it is a complete data section
    end = data.rfind(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00")
    cut = tmp_path / "unclosed.mcap"
    cut.write_bytes(data[:end])
    assert rec.complete
    run_fails(runner, cli, ["info", str(cut)], tmp_path, "ends without a footer")


def test_not_mcap(tmp_path, runner, cli):
    p = tmp_path / "notes.mcap"
    p.write_text("t,gyr_x\n0,1\n")
    run_fails(runner, cli, ["info", str(p)], tmp_path, "is not an MCAP file")
    run_fails(runner, cli, ["recover", str(p), "-o", str(tmp_path / "r.mcap")], tmp_path,
              "is not an MCAP file")


def test_empty_file(tmp_path, runner, cli):
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    run_fails(runner, cli, ["info", str(p)], tmp_path, "is empty")


def test_missing_input(tmp_path, runner, cli):
    run_fails(runner, cli, ["info", str(tmp_path / "nope.mcap")], tmp_path, "does not exist")


def test_missing_topic(good, tmp_path, runner, cli):
    line = run_fails(runner, cli, ["export", str(good), "--topic", "/elbow/imu", "-o",
                                   str(tmp_path / "o.csv")], tmp_path, "has no topic /elbow/imu")
    assert "(it has: /forearm/imu, /forearm/mag, /upper_arm/imu, /upper_arm/mag)" in line


def test_unknown_schema(tmp_path, runner, cli):
    from mcap.writer import Writer

    p = tmp_path / "json.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("Pose", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/pose", "json", sid)
        w.add_message(cid, log_time=1, data=b'{"x": 1}', publish_time=1)
        w.finish()
    run_fails(runner, cli, ["export", str(p), "--topic", "/pose", "-o", str(tmp_path / "o.csv")],
              tmp_path, "uses jsonschema/json; armtrack reads ROS 2 topics")
    # info still describes the file: it needs no decoder
    result = runner.invoke(cli, ["info", str(p)])
    assert result.exit_code == 0 and "/pose" in result.stdout


def test_undefined_type_in_schema(tmp_path, runner, cli):
    from mcap.writer import Writer

    p = tmp_path / "broken.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema("my_msgs/msg/Thing", "ros2msg", b"other_msgs/Missing part\n")
        cid = w.register_channel("/thing", "cdr", sid)
        w.add_message(cid, log_time=1, data=b"\x00\x01\x00\x00", publish_time=1)
        w.finish()
    run_fails(runner, cli, ["export", str(p), "--topic", "/thing", "-o", str(tmp_path / "o.csv")],
              tmp_path, "cannot parse schema my_msgs/msg/Thing")


def test_corrupt_chunk(good, tmp_path, runner, cli):
    from mcap.reader import make_reader

    with open(good, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(good.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # inside a compressed chunk
    p = tmp_path / "flipped.mcap"
    p.write_bytes(bytes(data))
    line = run_fails(runner, cli, ["info", str(p)], tmp_path, "chunk at byte")
    assert "CRC" in line or "decompress" in line
    # recover drops that chunk and keeps the others
    result = runner.invoke(cli, ["recover", str(p), "-o", str(tmp_path / "fixed.mcap")])
    assert result.exit_code == 0, result.output
    assert "skipped 1 damaged chunks" in result.stderr


def test_output_folder_missing(good, tmp_path, runner, cli):
    run_fails(runner, cli, ["export", str(good), "--topic", "/forearm/imu", "-o",
                            str(tmp_path / "no" / "such" / "o.csv")], tmp_path, "does not exist")


def test_csv_missing_columns(tmp_path, runner, cli):
    csv = tmp_path / "trial.csv"
    pd.DataFrame({"t": [0.0, 0.1], "gyr_x": [0, 0], "gyr_y": [0, 0]}).to_csv(csv, index=False)
    line = run_fails(runner, cli, ["import", str(csv), "--preset", "broad", "--segment", "forearm",
                                   "-o", str(tmp_path / "o.mcap")], tmp_path, "lacks the columns gyr_z")
    assert "(it has: t, gyr_x, gyr_y)" in line


def test_csv_text_in_numbers(tmp_path, runner, cli):
    csv = tmp_path / "trial.csv"
    csv.write_text("t,wx,wy,wz\n0,1,2,3\n0.1,1,oops,3\n")
    mapping = tmp_path / "m.json"
    mapping.write_text('{"time": "t", "gyro": ["wx", "wy", "wz"]}')
    run_fails(runner, cli, ["import", str(csv), "--mapping", str(mapping), "--segment", "forearm",
                            "-o", str(tmp_path / "o.mcap")], tmp_path, "holds text where numbers belong")


def test_csv_without_time(tmp_path, runner, cli):
    csv = tmp_path / "trial.csv"
    csv.write_text("t,wx,wy,wz\n0,1,2,3\n,1,2,3\n")
    mapping = tmp_path / "m.json"
    mapping.write_text('{"time": "t", "gyro": ["wx", "wy", "wz"]}')
    run_fails(runner, cli, ["import", str(csv), "--mapping", str(mapping), "--segment", "forearm",
                            "-o", str(tmp_path / "o.mcap")], tmp_path, "1 rows have no valid time")


def test_csv_mapping_typo(tmp_path, runner, cli):
    csv = tmp_path / "trial.csv"
    csv.write_text("t,wx,wy,wz\n0,1,2,3\n")
    mapping = tmp_path / "m.json"
    mapping.write_text('{"time": "t", "gryo": ["wx", "wy", "wz"]}')
    run_fails(runner, cli, ["import", str(csv), "--mapping", str(mapping), "--segment", "forearm",
                            "-o", str(tmp_path / "o.mcap")], tmp_path, "unknown keys gryo")


def test_csv_empty_and_not_csv(tmp_path, runner, cli):
    for name, body in (("empty.csv", b""), ("header.csv", b"t,gyr_x\n"), ("bin.csv.gz", b"\x1f\x8bjunk")):
        p = tmp_path / name
        p.write_bytes(body)
        run_fails(runner, cli, ["import", str(p), "--preset", "broad", "--segment", "forearm",
                                "-o", str(tmp_path / "o.mcap")], tmp_path, str(p))


def test_csv_nan_sensor_values_are_kept_with_a_warning(tmp_path, runner, cli):
    from armtrack.formats.mcap.reader import read_mcap

    csv = tmp_path / "trial.csv"
    csv.write_text("t,wx,wy,wz\n0,1,2,3\n0.01,,2,3\n0.02,1,2,3\n")
    mapping = tmp_path / "m.json"
    mapping.write_text('{"time": "t", "gyro": ["wx", "wy", "wz"]}')
    out = tmp_path / "o.mcap"
    result = runner.invoke(cli, ["import", str(csv), "--mapping", str(mapping), "--segment", "forearm",
                                 "-o", str(out), "-q"])
    assert result.exit_code == 0
    assert result.stderr == "Warning: gyro: 1 rows hold NaN or empty values; they are kept as NaN\n"
    rec = read_mcap(out, ["/forearm/imu", "/armtrack/log"])
    assert len(rec.topic("/forearm/imu")) == 3
    assert np.isnan(rec.topic("/forearm/imu")["angular_velocity"][1, 0])
    assert rec.topic("/armtrack/log").strings["msg"].startswith("gyro: 1 rows")


def test_real_process_has_no_traceback(tmp_path):
    p = tmp_path / "garbage.mcap"
    p.write_bytes(os.urandom(4096))
    out = subprocess.run(["armtrack", "info", str(p)], capture_output=True, text=True)
    assert out.returncode == 1
    assert out.stderr == f"Error: {p} is not an MCAP file (it does not start with the MCAP magic bytes)\n"


def test_usage_error_exits_2(runner, cli):
    result = runner.invoke(cli, ["export", "x.mcap"])
    assert result.exit_code == 2
    assert "Missing option '--topic'" in result.stderr


def test_stdin_garbage(tmp_path):
    out = subprocess.run(["armtrack", "info", "-"], input=b"\x89MCAP0\r\n\x01\xff\xff", capture_output=True)
    assert out.returncode == 1
    assert out.stderr.decode().startswith("Error: stdin is truncated")


def test_chunk_crc_mismatch_is_caught(tmp_path, runner, cli):
    """A chunk whose bytes decompress fine but differ from what was written (CRC)."""
    import struct

    from armtrack.formats.mcap.writer import WriterSettings

    path = tmp_path / "plain.mcap"
    write_two_imus(path, n=500, settings=WriterSettings(compression=""))
    data = bytearray(path.read_bytes())
    start = data.find(b"\x06", 8)  # the first chunk record follows header, schemas, channels
    while data[start] != 0x06 or struct.unpack_from("<Q", data, start + 1)[0] > len(data):
        start = data.find(b"\x06", start + 1)
    body = start + 9 + 8 + 8 + 8 + 4 + 4 + 0 + 8  # times, size, crc, empty compression, length
    data[body + 100] ^= 0x01  # one bit of one message
    bad = tmp_path / "bitflip.mcap"
    bad.write_bytes(bytes(data))
    run_fails(runner, cli, ["info", str(bad)], tmp_path, "fails its CRC check")


@pytest.mark.parametrize("command, args", [
    ("simulate", ["--duration", "inf"]), ("simulate", ["--rate", "nan"]), ("simulate", ["--impacts", "inf"]),
    ("simulate", ["--heading", "nan"]), ("emulate", ["IN", "--junk", "nan"]), ("emulate", ["IN", "--drop", "1.5"]),
    ("emulate", ["IN", "--speed", "0"]), ("kinematics", ["IN", "--pose-at", "inf"]), ("replay", ["IN", "--speed", "-1"]),
    ("capture", ["--from-file", "IN", "--flush-interval", "nan"]),
    ("capture", ["--from-file", "IN", "--start-time", "-5"]), ("calibrate", ["fit", "IN", "--gravity", "-1"]),
])
def test_a_number_that_is_not_finite_or_out_of_range_is_refused(tmp_path, runner, cli, command, args):
    out = tmp_path / "x.out"
    inp = tmp_path / "in.mcap"
    inp.write_bytes(b"")
    result = runner.invoke(cli, [command, *[str(inp) if a == "IN" else a for a in args],
                                 *(["-o", str(out)] if command != "replay" else [])])
    assert result.exit_code == 2, result.output
    last = result.output.strip().splitlines()[-1]
    assert last.startswith(f"Error: Invalid value for '{args[-2]}': ") and ("is not a finite number" in last
                                                                              or "is not in the range" in last), last
    assert not out.exists()
