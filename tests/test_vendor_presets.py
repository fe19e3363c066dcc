"""Vendor export presets (x-IMU3, Movella DOT) and messy clocks, through ``armtrack import``.

Every sample file is written here to the layout its vendor documents (docs/import.md): header
lines, column names, units and separators; the numbers are read back from the MCAP file and
checked value by value against what was written, converted to SI.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtrack.formats.mcap.reader import read_mcap
from test_bad_input import run_fails

DEG = np.pi / 180.0
G = 9.80665
AU_WARNING = ("mag: a.u. is a relative unit (1 = the field strength the device was calibrated in), not tesla; "
              "/forearm/mag keeps the values as recorded")


def formatted(values: np.ndarray, decimals: int = 6) -> tuple[list[list[str]], np.ndarray]:
    """Rows of numbers as an exporter prints them, and the exact numbers those strings hold."""
    text = [[f"{v:.{decimals}f}" for v in row] for row in values]
    return text, np.array([[float(s) for s in row] for row in text])


def write_csv(path, header: list[str], columns: list[list[list[str]] | np.ndarray], preamble: str = ""):
    """A comma-separated file: the preamble as is, the header line, then the columns side by side."""
    blocks = [np.asarray(c, dtype=object).reshape(len(c), -1) for c in columns]
    rows = np.hstack(blocks)
    body = "\n".join(",".join(str(v) for v in row) for row in rows)
    path.write_text(preamble + ",".join(header) + "\n" + body + "\n", encoding="utf-8")


# --- x-IMU3 -------------------------------------------------------------------------------------

XIMU3_INERTIAL = ["Timestamp (us)", "Gyroscope X (deg/s)", "Gyroscope Y (deg/s)", "Gyroscope Z (deg/s)",
                  "Accelerometer X (g)", "Accelerometer Y (g)", "Accelerometer Z (g)"]
XIMU3_MAGNETOMETER = ["Timestamp (us)", "X (a.u.)", "Y (a.u.)", "Z (a.u.)"]


def write_ximu3_device(folder, mag_header=XIMU3_MAGNETOMETER, seed=3):
    """One device's folder as the x-IMU3 software writes it: 100 Hz inertial, 20 Hz magnetometer, own stamps."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True)
    t_inertial = 19_150_794 + np.arange(200) * 10_000 + rng.integers(-12, 13, 200)  # us since start up
    gyro, gyro_v = formatted(rng.normal(0, 30, (200, 3)))
    acc, acc_v = formatted(rng.normal(0, 0.05, (200, 3)) + [0, 0, 1])
    write_csv(folder / "Inertial.csv", XIMU3_INERTIAL, [t_inertial[:, None], gyro, acc])
    t_mag = 19_146_542 + np.arange(10) * 49_107 + rng.integers(-20, 21, 10)  # its own sample clock
    mag, mag_v = formatted(rng.normal([-0.18, -0.41, -1.14], 0.01, (10, 3)))
    write_csv(folder / "Magnetometer.csv", mag_header, [t_mag[:, None], mag])
    quat, _ = formatted(np.tile([1.0, 0.0, 0.0, 0.0], (200, 1)))  # the device's AHRS: not imported
    write_csv(folder / "Quaternion.csv", ["Timestamp (us)", "W", "X", "Y", "Z"], [t_inertial[:, None], quat])
    return {"t_inertial": t_inertial, "gyro": gyro_v, "acc": acc_v, "t_mag": t_mag, "mag": mag_v}


@pytest.mark.parametrize("given", ["folder", "Inertial.csv"])
def test_ximu3_folder_keeps_both_clocks(tmp_path, runner, cli, given):
    folder = tmp_path / "Logged Data" / "x-IMU3 673B204B (UDP)"
    written = write_ximu3_device(folder)
    out = tmp_path / "arm.mcap"
    source = folder if given == "folder" else folder / "Inertial.csv"
    result = runner.invoke(cli, ["import", str(source), "--preset", "x-imu3", "--segment", "forearm", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert result.stderr == (
        f"Warning: {AU_WARNING}\n"
        "imported 210 samples from 2 files\n"
        "  /forearm/imu: 200 messages\n"
        "  /forearm/mag: 10 messages\n"
    )
    rec = read_mcap(out, None)
    assert sorted(rec.topics) == ["/armtrack/log", "/forearm/imu", "/forearm/mag"]
    imu, mag = rec.topic("/forearm/imu"), rec.topic("/forearm/mag")
    np.testing.assert_array_equal(imu.t, written["t_inertial"] * 1000)
    np.testing.assert_allclose(imu["angular_velocity"], written["gyro"] * DEG, rtol=1e-14, atol=0)
    np.testing.assert_allclose(imu["linear_acceleration"], written["acc"] * G, rtol=1e-14, atol=0)
    assert imu["orientation_covariance"][0, 0] == -1.0 and imu.strings["frame_id"] == "forearm"
    np.testing.assert_array_equal(mag.t, written["t_mag"] * 1000)  # the magnetometer's own stamps and rate
    np.testing.assert_allclose(mag["magnetic_field"], written["mag"], rtol=1e-14, atol=0)  # a.u., as recorded
    assert rec.topic("/armtrack/log").strings["msg"] == AU_WARNING
    prov = rec.metadata_records("armtrack.provenance")[0]
    assert sorted(json.loads(prov["inputs"])) == [str(folder / "Inertial.csv"), str(folder / "Magnetometer.csv")]


def test_ximu3_earlier_magnetometer_headings(tmp_path, runner, cli):
    folder = tmp_path / "x-IMU3 - F7E4-5410-EC7B-D7E7 (USB)"
    written = write_ximu3_device(folder, ["Timestamp (us)", "X Axis (a.u.)", "Y Axis (a.u.)", "Z Axis (a.u.)"])
    out = tmp_path / "arm.mcap"
    result = runner.invoke(cli, ["import", str(folder), "--preset", "x-imu3", "--segment", "forearm", "-o", str(out),
                                 "-q"])
    assert result.exit_code == 0, result.output
    np.testing.assert_allclose(read_mcap(out, ["/forearm/mag"]).topic("/forearm/mag")["magnetic_field"],
                               written["mag"], rtol=1e-14, atol=0)


def test_ximu3_without_magnetometer_file(tmp_path, runner, cli):
    folder = tmp_path / "x-IMU3 673B204B (UDP)"
    write_ximu3_device(folder)
    (folder / "Magnetometer.csv").unlink()
    result = runner.invoke(cli, ["import", str(folder), "--preset", "x-imu3", "--segment", "forearm",
                                 "-o", str(tmp_path / "arm.mcap")])
    assert result.exit_code == 0, result.output
    assert result.stderr == "imported 200 samples\n  /forearm/imu: 200 messages\n"


def test_ximu3_wrong_sources_are_one_clear_error(tmp_path, runner, cli):
    logged = tmp_path / "Logged Data"
    for name in ("x-IMU3 673B204B (UDP)", "x-IMU3 8A1C0F22 (UDP)"):
        write_ximu3_device(logged / name)
    out = ["--preset", "x-imu3", "--segment", "forearm", "-o", str(tmp_path / "o.mcap")]
    line = run_fails(runner, cli, ["import", str(logged), *out], tmp_path, "holds the exports of 2 devices")
    assert "(x-IMU3 673B204B (UDP), x-IMU3 8A1C0F22 (UDP))" in line
    run_fails(runner, cli, ["import", str(logged / "x-IMU3 673B204B (UDP)" / "Quaternion.csv"), *out], tmp_path,
              "give that folder or its Inertial.csv")
    mapping = tmp_path / "m.json"
    mapping.write_text('{"mag_unit": "uT"}')
    run_fails(runner, cli, ["import", str(logged / "x-IMU3 673B204B (UDP)"), "--mapping", str(mapping), *out],
              tmp_path, "--preset x-imu3 reads several files; --mapping cannot override it")


# --- Movella DOT --------------------------------------------------------------------------------

DOT_PREAMBLE = (
    "sep=,\n"
    "DeviceTag:,forearm,,,,,,,,,,,,,,,,,\n"
    "FirmwareVersion:,2.6.0,,,,,,,,,,,,,,,,,\n"
    "AppVersion:,2023.6.0,,,,,,,,,,,,,,,,,\n"
    "SyncStatus:,Synced,,,,,,,,,,,,,,,,,\n"
    "OutputRate:,60Hz,,,,,,,,,,,,,,,,,\n"
    "FilterProfile:,General,,,,,,,,,,,,,,,,,\n"
    "Measurement Mode:,Custom Mode 5,,,,,,,,,,,,,,,,,\n"
    "StartTime:,2024-05-01 10:00:00.000 +0200,,,,,,,,,,,,,,,,,\n"
    "\u00a9 Movella Technologies B. V. 2005-2024,,,,,,,,,,,,,,,,,,,\n"
    "\n"
)
DOT_QUAT = ["Quat_W", "Quat_X", "Quat_Y", "Quat_Z"]
DOT_ACC = ["Acc_X", "Acc_Y", "Acc_Z"]
DOT_GYR = ["Gyr_X", "Gyr_Y", "Gyr_Z"]
DOT_MAG = ["Mag_X", "Mag_Y", "Mag_Z"]


def dot_clock(n: int, first_us: int) -> np.ndarray:
    """SampleTimeFine at 60 Hz: device microseconds, wrapping at 2**32 (the unwrapped stamps are returned)."""
    return first_us + np.arange(n, dtype=np.int64) * 16_667


def test_movella_dot_export_with_device_orientation(tmp_path, runner, cli):
    rng = np.random.default_rng(7)
    n = 120
    t_us = dot_clock(n, 2**32 - 1_000_000)  # the counter wraps one second into the recording
    q = rng.normal(size=(n, 4))
    quat, quat_v = formatted(q / np.linalg.norm(q, axis=1)[:, None])
    acc, acc_v = formatted(rng.normal(0, 0.3, (n, 3)) + [0, 0, 9.81])
    gyr, gyr_v = formatted(rng.normal(0, 40, (n, 3)))
    mag, mag_v = formatted(rng.normal([0.3, 0.2, -0.9], 0.02, (n, 3)))
    csv = tmp_path / "forearm_20240501_100000_000.csv"
    write_csv(csv, ["PacketCounter", "SampleTimeFine", *DOT_QUAT, *DOT_ACC, *DOT_GYR, *DOT_MAG, "Status"],
              [np.arange(n)[:, None], (t_us % 2**32)[:, None], quat, acc, gyr, mag, np.zeros((n, 1), int)],
              DOT_PREAMBLE)
    out = tmp_path / "dot.mcap"
    result = runner.invoke(cli, ["import", str(csv), "--preset", "movella-dot", "--segment", "forearm",
                                 "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert result.stderr == (
        f"Warning: {AU_WARNING}\n"
        "imported 120 samples\n"
        "  /forearm/imu: 120 messages\n"
        "  /forearm/mag: 120 messages\n"
        "  /forearm/orientation/device: 120 messages\n"
    )
    rec = read_mcap(out, None)
    imu, magnetic = rec.topic("/forearm/imu"), rec.topic("/forearm/mag")
    np.testing.assert_array_equal(imu.t, t_us * 1000)  # continuous across the counter's wrap
    np.testing.assert_allclose(imu["angular_velocity"], gyr_v * DEG, rtol=1e-14, atol=0)
    np.testing.assert_allclose(imu["linear_acceleration"], acc_v, rtol=1e-14, atol=0)
    np.testing.assert_array_equal(magnetic.t, t_us * 1000)
    np.testing.assert_allclose(magnetic["magnetic_field"], mag_v, rtol=1e-14, atol=0)
    device = rec.topic("/forearm/orientation/device")
    assert device.type_name == "geometry_msgs/msg/QuaternionStamped" and device.strings["frame_id"] == "world"
    np.testing.assert_array_equal(device.t, t_us * 1000)
    # q_LS, L = ENU, scalar first: armtrack's q_W<-S as it is, normalised after six decimals
    np.testing.assert_allclose(device["quaternion"], quat_v / np.linalg.norm(quat_v, axis=1)[:, None],
                               rtol=0, atol=1e-15)


def test_movella_dot_export_without_magnetometer_or_quaternion(tmp_path, runner, cli):
    rng = np.random.default_rng(8)
    n = 60
    t_us = dot_clock(n, 5_000_000)
    acc, acc_v = formatted(rng.normal(0, 0.3, (n, 3)))
    gyr, gyr_v = formatted(rng.normal(0, 40, (n, 3)))
    csv = tmp_path / "dot_rate_quantities.csv"
    write_csv(csv, ["PacketCounter", "SampleTimeFine", *DOT_ACC, *DOT_GYR], [np.arange(n)[:, None], t_us[:, None],
                                                                            acc, gyr], DOT_PREAMBLE)
    out = tmp_path / "dot.mcap"
    result = runner.invoke(cli, ["import", str(csv), "--preset", "movella-dot", "--segment", "forearm",
                                 "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert result.stderr == "imported 60 samples\n  /forearm/imu: 60 messages\n"
    imu = read_mcap(out, ["/forearm/imu"]).topic("/forearm/imu")
    np.testing.assert_allclose(imu["angular_velocity"], gyr_v * DEG, rtol=1e-14, atol=0)
    np.testing.assert_allclose(imu["linear_acceleration"], acc_v, rtol=1e-14, atol=0)


def test_movella_dot_file_without_its_column_header(tmp_path, runner, cli):
    csv = tmp_path / "dot.csv"
    csv.write_text(DOT_PREAMBLE + "Counter,Time\n1,2\n")
    run_fails(runner, cli, ["import", str(csv), "--preset", "movella-dot", "--segment", "forearm",
                            "-o", str(tmp_path / "o.mcap")], tmp_path,
              f"{csv} has no column header starting with 'PacketCounter'")


# --- messy clocks -------------------------------------------------------------------------------


@pytest.fixture
def gyro_log(tmp_path):
    """A plain gyro log at 100 Hz and the mapping that reads it: (csv path, mapping path, t (n,), gyro (n, 3))."""
    rng = np.random.default_rng(11)
    t = np.round(np.arange(570) * 0.01 + 0.5, 6)
    gyro = np.round(rng.normal(0, 1, (570, 3)), 6)
    mapping = tmp_path / "columns.json"
    mapping.write_text(json.dumps({"time": "t", "gyro": ["wx", "wy", "wz"]}))
    return tmp_path / "log.csv", mapping, t, gyro


def import_log(runner, cli, csv, mapping, out, t, gyro):
    write_csv(csv, ["t", "wx", "wy", "wz"], [formatted(t[:, None])[0], formatted(gyro)[0]])
    return runner.invoke(cli, ["import", str(csv), "--mapping", str(mapping), "--segment", "forearm", "-o", str(out)])


def test_repeated_rows_of_an_upsampling_logger_are_dropped_and_counted(gyro_log, tmp_path, runner, cli):
    csv, mapping, t, gyro = gyro_log
    rng = np.random.default_rng(12)
    rows = np.sort(np.concatenate([np.arange(570), rng.choice(570, 430)]))  # 430 of 1000 rows (43 %) repeat
    out = tmp_path / "log.mcap"
    result = import_log(runner, cli, csv, mapping, out, t[rows], gyro[rows])
    assert result.exit_code == 0, result.output
    note = f"{csv}: 430 exact repeats (same stamp, same values) dropped"
    assert result.stderr == (f"Warning: {note}\nimported 570 samples\n  /forearm/imu: 570 messages\n"
                             f"  {csv}: 1000 rows, 570 kept; 430 repeated rows dropped\n")
    rec = read_mcap(out, ["/forearm/imu", "/armtrack/log"])
    imu = rec.topic("/forearm/imu")
    np.testing.assert_array_equal(imu.t, np.rint(t * 1e9).astype(np.int64))
    np.testing.assert_allclose(imu["angular_velocity"], gyro, rtol=1e-14, atol=0)
    assert rec.topic("/armtrack/log").strings["msg"] == note


def test_stamps_slightly_out_of_order_are_sorted(gyro_log, tmp_path, runner, cli):
    csv, mapping, t, gyro = gyro_log
    rows = np.arange(570)
    for i in (40, 41 + 100, 300):  # three neighbouring pairs swapped in transit
        rows[[i, i + 1]] = rows[[i + 1, i]]
    out = tmp_path / "log.mcap"
    result = import_log(runner, cli, csv, mapping, out, t[rows], gyro[rows])
    assert result.exit_code == 0, result.output
    note = f"{csv}: 6 samples arrived out of order and were put in time order"
    assert result.stderr == (f"Warning: {note}\nimported 570 samples\n  /forearm/imu: 570 messages\n"
                             f"  {csv}: 570 rows, 570 kept; 6 rows put in time order\n")
    imu = read_mcap(out, ["/forearm/imu"]).topic("/forearm/imu")
    np.testing.assert_array_equal(imu.t, np.rint(t * 1e9).astype(np.int64))
    np.testing.assert_allclose(imu["angular_velocity"], gyro, rtol=1e-14, atol=0)


def test_clock_that_jumps_back_is_an_error(gyro_log, tmp_path, runner, cli):
    csv, mapping, t, gyro = gyro_log
    t = np.where(np.arange(570) >= 200, t - 1.5, t)  # a clock reset 2 s into the recording
    write_csv(csv, ["t", "wx", "wy", "wz"], [formatted(t[:, None])[0], formatted(gyro)[0]])
    line = run_fails(runner, cli, ["import", str(csv), "--mapping", str(mapping), "--segment", "forearm",
                                   "-o", str(tmp_path / "log.mcap")], tmp_path,
                     "stamp 200 (1.000000 s) goes back 1.490000 s")
    assert line.startswith(f"Error: {csv}: stamp 200 ") and "a clock that jumped back" in line


def test_stamp_repeated_with_other_values_is_an_error(gyro_log, tmp_path, runner, cli):
    csv, mapping, t, gyro = gyro_log
    t = t.copy()
    t[301] = t[300]  # the same stamp twice, with two different readings
    write_csv(csv, ["t", "wx", "wy", "wz"], [formatted(t[:, None])[0], formatted(gyro)[0]])
    line = run_fails(runner, cli, ["import", str(csv), "--mapping", str(mapping), "--segment", "forearm",
                                   "-o", str(tmp_path / "log.mcap")], tmp_path,
                     "stamp 301 (3.500000 s) repeats the one before it with other values")
    assert line.startswith(f"Error: {csv}: stamp 301 ")
