"""The command line: exact output of each command on known files, and stdin/stdout pipes."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pandas as pd
import pytest

from armtrack import __version__
from armtrack.formats.mcap.reader import read_mcap
from conftest import SAMPLE, write_two_imus


def test_info_text_exact(recording, runner, cli):
    path, _ = recording
    result = runner.invoke(cli, ["info", str(path)])
    assert result.exit_code == 0, result.output
    row = "{:<14}  {:<29}  {:>8} msgs     200.00 Hz  jitter      0.0 us      9.995 s"
    expected = "\n".join(
        [
            f"file:        {path}",
            f"written by:  armtrack {__version__} (profile ros2)",
            "messages:    8000 in 4 topics, 32 chunks",
            "duration:    9.996 s",
            "topics:",
            "  " + row.format("/forearm/imu", "sensor_msgs/msg/Imu", 2000),
            "  " + row.format("/forearm/mag", "sensor_msgs/msg/MagneticField", 2000),
            "  " + row.format("/upper_arm/imu", "sensor_msgs/msg/Imu", 2000),
            "  " + row.format("/upper_arm/mag", "sensor_msgs/msg/MagneticField", 2000),
            "metadata:",
            "  armtrack.capture: device=test, rate_hz=200.0",
            "attachments:",
            "  arm.json (application/json, 25 bytes)",
            "",
        ]
    )
    assert result.stdout == expected


def test_info_json(recording, runner, cli):
    path, _ = recording
    result = runner.invoke(cli, ["info", str(path), "--json"])
    assert result.exit_code == 0
    info = json.loads(result.stdout)
    assert info["message_count"] == 8000
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/upper_arm/imu"]["rate_hz"] == 200.0
    assert topics["/upper_arm/imu"]["time_source"] == "header"
    assert topics["/upper_arm/mag"]["start_s"] == 1.001
    assert info["attachments"] == [{"name": "arm.json", "media_type": "application/json", "bytes": 25}]


def test_info_reports_gaps_and_backwards_stamps(tmp_path, runner, cli):
    from armtrack.formats.mcap.writer import McapWriter

    t = np.arange(1000, dtype=np.int64) * 10_000_000
    t = np.delete(t, np.arange(500, 520))
    t[100], t[101] = t[101], t[100]
    path = tmp_path / "gappy.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f)
        # header stamps out of order, received (log time) in order
        w.write_topic("/forearm/imu", "sensor_msgs/msg/Imu", {"t": t}, frame_id="forearm",
                      log_time=np.sort(t))
        w.finish()
    result = runner.invoke(cli, ["info", str(path)])
    assert result.exit_code == 0
    line = [ln for ln in result.stdout.splitlines() if "/forearm/imu" in ln][0]
    assert line.endswith(
        "3 gaps (~22 samples missing, longest 0.210 s); 1 steps back in time"
    ), line


def test_info_on_sample_log(runner, cli):
    result = runner.invoke(cli, ["info", str(SAMPLE)])
    assert result.exit_code == 0
    line = [ln for ln in result.stdout.splitlines() if ln.startswith("  /forearm/imu ")][0]
    assert line.split()[:4] == ["/forearm/imu", "sensor_msgs/msg/Imu", "21429", "msgs"]
    assert "285.71 Hz" in line


def test_export_csv_matches_decoded_topic(recording, runner, cli, tmp_path):
    path, written = recording
    out = tmp_path / "imu.csv"
    result = runner.invoke(cli, ["export", str(path), "--topic", "/upper_arm/imu", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert result.stderr == "exported 2000 rows of /upper_arm/imu\n"
    df = pd.read_csv(out)
    assert list(df.columns[:3]) == ["t_ns", "t_s", "log_time_ns"]
    np.testing.assert_array_equal(df["t_ns"].to_numpy(), written["/upper_arm/imu"]["t"])
    got = df[["angular_velocity.x", "angular_velocity.y", "angular_velocity.z"]].to_numpy()
    np.testing.assert_array_equal(got, written["/upper_arm/imu"]["angular_velocity"])  # exact
    np.testing.assert_array_equal(df["orientation.w"].to_numpy(), 1.0)


def test_export_parquet(recording, runner, cli, tmp_path):
    path, written = recording
    out = tmp_path / "mag.parquet"
    result = runner.invoke(cli, ["export", str(path), "--topic", "/forearm/mag", "--format", "parquet",
                                 "-o", str(out)])
    assert result.exit_code == 0, result.output
    df = pd.read_parquet(out)
    np.testing.assert_array_equal(df["magnetic_field.z"].to_numpy(),
                                  written["/forearm/mag"]["magnetic_field"][:, 2])


def test_export_parquet_holds_the_csv_table(recording, runner, cli, tmp_path):
    """Parquet, written from the columns without pandas, is the table that CSV export writes."""
    path, _ = recording
    for fmt in ("csv", "parquet"):
        r = runner.invoke(cli, ["export", str(path), "--topic", "/upper_arm/imu", "--format", fmt,
                                "-o", str(tmp_path / f"imu.{fmt}")])
        assert r.exit_code == 0, r.output
    from_csv = pd.read_csv(tmp_path / "imu.csv")
    from_parquet = pd.read_parquet(tmp_path / "imu.parquet")
    assert list(from_parquet.columns) == list(from_csv.columns)
    pd.testing.assert_frame_equal(from_parquet, from_csv, check_dtype=False)


def test_pipe_stdin_to_stdout(recording, tmp_path):
    """recover - -o - | export - : both ends of a shell pipeline."""
    path, written = recording
    with open(path, "rb") as f:
        rec = subprocess.run(["armtrack", "recover", "-", "-o", "-"], stdin=f, capture_output=True,
                             check=True)
    assert rec.stderr.decode().startswith("kept 8000 messages in 4 topics")
    exp = subprocess.run(["armtrack", "export", "-", "--topic", "/forearm/imu", "-o", "-"],
                         input=rec.stdout, capture_output=True, check=True)
    lines = exp.stdout.decode().splitlines()
    assert len(lines) == 2001
    first = dict(zip(lines[0].split(","), lines[1].split(",")))
    assert int(first["t_ns"]) == written["/forearm/imu"]["t"][0]
    assert float(first["linear_acceleration.z"]) == written["/forearm/imu"]["linear_acceleration"][0, 2]


def test_recover_keeps_complete_chunks_of_a_cut_file(recording, runner, cli, tmp_path):
    path, written = recording
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "fixed.mcap"
    result = runner.invoke(cli, ["recover", str(cut), "-o", str(out)])
    assert result.exit_code == 0, result.output
    rec = read_mcap(out, None)
    kept = sum(len(t) for t in rec.topics.values())
    assert 0 < kept < 8000
    assert result.stderr.startswith(f"kept {kept} messages in 4 topics from ")
    # every kept message is exactly what was written, in order: a prefix of each topic
    for topic, data_ in rec.topics.items():
        n = len(data_)
        np.testing.assert_array_equal(data_.t, written[topic]["t"][:n])
    # metadata and attachments before the cut are kept, and recover adds its provenance
    assert rec.attachment("arm.json") is None or rec.attachment("arm.json").data
    assert [m["stage"] for m in rec.metadata_records("armtrack.provenance")] == ["recover"]


def test_import_broad_preset(tmp_path, runner, cli):
    csv = tmp_path / "trial.csv"
    n = 300
    t = np.arange(n) / 285.714
    df = pd.DataFrame({
        "t": t,
        "gyr_x": 0.01, "gyr_y": -0.02, "gyr_z": 0.03,
        "acc_x": 0.1, "acc_y": 0.2, "acc_z": 9.8,
        "mag_x": 10.0, "mag_y": 20.0, "mag_z": -40.0,
        "gt_qw": 1.0, "gt_qx": 0.0, "gt_qy": 0.0, "gt_qz": 0.0,
        "gt_px": 0.5, "gt_py": 0.6, "gt_pz": 0.7,
        "movement": (np.arange(n) > 100).astype(int),
    })
    df.loc[:9, ["gt_qw", "gt_qx", "gt_qy", "gt_qz"]] = np.nan  # reference gaps, as in BROAD
    df.to_csv(csv, index=False)
    out = tmp_path / "trial.mcap"
    result = runner.invoke(cli, ["import", str(csv), "--preset", "broad", "--segment", "forearm",
                                 "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert result.stderr == (
        "imported 300 samples\n"
        "  /forearm/imu: 300 messages\n"
        "  /forearm/mag: 300 messages\n"
        "  /truth/forearm/movement: 300 messages\n"
        "  /truth/forearm/orientation: 290 messages\n"
        "  /truth/forearm/position: 300 messages\n"
    )
    rec = read_mcap(out, None)
    imu = rec.topic("/forearm/imu")
    np.testing.assert_array_equal(imu.t, np.rint(t * 1e9).astype(np.int64))
    np.testing.assert_array_equal(imu["angular_velocity"][0], [0.01, -0.02, 0.03])
    assert imu["orientation_covariance"][0, 0] == -1.0  # no orientation in raw IMU data
    mag = rec.topic("/forearm/mag")
    np.testing.assert_allclose(mag["magnetic_field"][0], [10e-6, 20e-6, -40e-6], rtol=1e-15)
    assert mag.strings["frame_id"] == "forearm"
    truth = rec.topic("/truth/forearm/orientation")
    assert truth.strings["frame_id"] == "world"
    np.testing.assert_array_equal(truth.t, imu.t[10:])
    assert rec.topic("/truth/forearm/movement")["data"].sum() == n - 101
    prov = rec.metadata_records("armtrack.provenance")
    assert len(prov) == 1 and prov[0]["stage"] == "import"


def test_import_with_mapping_file(tmp_path, runner, cli):
    csv = tmp_path / "log.csv"
    pd.DataFrame({"time_ms": [0, 10, 20], "wx": [90.0, 0, 0], "wy": 0.0, "wz": 0.0,
                  "ax": 0.0, "ay": 0.0, "az": 1.0}).to_csv(csv, index=False)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"time": "time_ms", "time_unit": "ms", "gyro": ["wx", "wy", "wz"],
                                   "gyro_unit": "deg/s", "accel": ["ax", "ay", "az"], "accel_unit": "g"}))
    out = tmp_path / "log.mcap"
    result = runner.invoke(cli, ["import", str(csv), "--mapping", str(mapping), "--segment", "upper_arm",
                                 "-o", str(out), "-q"])
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    imu = read_mcap(out, ["/upper_arm/imu"]).topic("/upper_arm/imu")
    np.testing.assert_array_equal(imu.t, [0, 10_000_000, 20_000_000])
    np.testing.assert_allclose(imu["angular_velocity"][0], [np.pi / 2, 0, 0], rtol=1e-15)
    np.testing.assert_allclose(imu["linear_acceleration"][:, 2], 9.80665, rtol=1e-15)


def test_help_has_examples(runner, cli):
    for cmd in ("info", "import", "export", "recover"):
        result = runner.invoke(cli, [cmd, "--help"])
        assert result.exit_code == 0
        assert "Example" in result.stdout and "armtrack " + cmd in result.stdout


def test_progress_only_on_a_terminal(monkeypatch, capsys):
    import io

    from armtrack.cli.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    monkeypatch.setattr("sys.stderr", term)
    Progress("fuse", quiet=False)("reading")
    Progress("fuse", quiet=True)("hidden")
    assert term.getvalue().startswith("armtrack fuse: reading (")
    assert "hidden" not in term.getvalue()
    pipe = io.StringIO()  # not a terminal: nothing
    monkeypatch.setattr("sys.stderr", pipe)
    Progress("fuse", quiet=False)("reading")
    assert pipe.getvalue() == ""


def test_export_format_follows_the_output_name(tmp_path, runner, cli):
    """-o x.parquet writes Parquet without --format; a format that contradicts the name is refused;
    the CSV pyarrow writes reads back to the values pandas' writer gives."""
    pytest.importorskip("pyarrow")
    from armtrack.formats.tables.export import table_of, write_table

    path = tmp_path / "two.mcap"
    write_two_imus(path, n=300)
    r = runner.invoke(cli, ["export", str(path), "--topic", "/upper_arm/imu", "-o", str(tmp_path / "a.parquet")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "a.parquet").read_bytes()[:4] == b"PAR1"
    r = runner.invoke(cli, ["export", str(path), "--topic", "/upper_arm/imu", "--format", "csv",
                            "-o", str(tmp_path / "b.parquet")])
    assert r.exit_code == 1 and r.stderr == (
        f"Error: --format csv but the output {tmp_path / 'b.parquet'} is named as parquet; change one of them\n")
    assert not (tmp_path / "b.parquet").exists()
    r = runner.invoke(cli, ["export", str(path), "--topic", "/upper_arm/imu", "-o", str(tmp_path / "a.csv")])
    assert r.exit_code == 0, r.output
    write_table(table_of(read_mcap(path, ["/upper_arm/imu"]).topic("/upper_arm/imu")), "csv", tmp_path / "pd.csv")
    ours, theirs = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "pd.csv")
    assert list(ours.columns) == list(theirs.columns) and ours.equals(theirs)
