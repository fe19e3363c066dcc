"""capture and emulate for the sensors people own: WitMotion (standard protocol) and x-IMU3.

Truth: the simulator's samples, through the emulator's exact counts (WitMotion) or float32
values (x-IMU3); for x-IMU3 also x-io's own decoder (the ``ximu3`` package) on the same bytes.
Live: the emulated bytes written to a pty the capture holds open, two ports in one recording,
a port that fails, bytes that do not decode, and --configure's bytes on the wire.
"""

from __future__ import annotations

import os
import re
import subprocess
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from armtrack.device import witmotion as wit
from armtrack.device import ximu3 as xi
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.wire.samples import Samples
from armtrack.formats.wire.witmotion import WitMotionParser, encode_packets
from armtrack.formats.wire.ximu3 import XIMU3Parser, encode_binary
from armtrack.pipeline.capture.emulate import Faults
from armtrack.pipeline.capture.emulate_devices import XIMU3_AU_T, emulate_protocol
from armtrack.pipeline.capture.run import capture_file
from test_capture import _drained, _opened, simulated  # noqa: F401 (a fixture)

RATE = 100.0  # the simulation's IMU rate, Hz


@pytest.fixture(scope="module")
def sim(simulated):
    """test_capture's 10 s simulated session (100 Hz IMUs, 50 Hz fields)."""
    return simulated / "sim.mcap"


def _imu(path, seg):
    return read_mcap(path, None).topic(f"/{seg}/imu")


# --- WitMotion ---------------------------------------------------------------------------------------------


def test_witmotion_round_trip_keeps_every_sample_scaled_and_stamped_by_the_rate(sim, tmp_path, runner, cli):
    r = runner.invoke(cli, ["emulate", str(sim), "--protocol", "witmotion", "--segment", "forearm",
                            "-o", str(tmp_path / "w.bin")])
    assert r.exit_code == 0 and r.stderr.startswith("sent 1000 frames (forearm 1000), 44000 bytes")
    r = runner.invoke(cli, ["capture", "--from-file", f"forearm={tmp_path / 'w.bin'}", "--protocol", "witmotion",
                            "--rate", "100", "-o", str(tmp_path / "w.mcap")])
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines() == [
        "forearm: 1000 samples over 9.99 s, 0 lost in 0 gaps, 0 duplicates, 0 saturated, 1000 field samples",
        "rejected: 0 checksum errors, 0 resyncs (0 bytes skipped) of 44000 bytes read"]
    src, got = _imu(sim, "forearm"), _imu(tmp_path / "w.mcap", "forearm")
    np.testing.assert_array_equal(got.t, np.arange(1000) * 10_000_000)  # replayed: the count over the rate
    # the datasheet's scales: 16 g and 2000 deg/s over 32768 counts
    np.testing.assert_array_equal(got["linear_acceleration"],
                                  np.rint(src["linear_acceleration"] / wit.ACC_LSB) * wit.ACC_LSB)
    np.testing.assert_array_equal(got["angular_velocity"], np.rint(src["angular_velocity"] / wit.GYRO_LSB) * wit.GYRO_LSB)
    assert wit.ACC_LSB == pytest.approx(16 * 9.80665 / 32768) and wit.GYRO_LSB == pytest.approx(np.radians(2000) / 32768)


def test_witmotion_damaged_packets_are_counted_and_every_intact_sample_kept(sim, tmp_path):
    clean = tmp_path / "clean.bin"
    emulate_protocol(sim, clean, protocol="witmotion", segment="upper_arm")
    capture_file(clean, tmp_path / "clean.mcap", protocol="witmotion", segment="upper_arm", rate_hz=RATE)
    sent = emulate_protocol(sim, tmp_path / "bad.bin", protocol="witmotion", segment="upper_arm",
                            faults=Faults(junk_rate=0.05, bit_flip_rate=0.05, seed=11))
    got = capture_file(tmp_path / "bad.bin", tmp_path / "bad.mcap", protocol="witmotion", segment="upper_arm",
                       rate_hz=RATE)
    assert sent.corrupted > 30 and sent.junk_bytes > 500
    m = got.modules["upper_arm"]
    assert m.frames == sent.frames["upper_arm"]  # every intact sample, no damaged one
    assert m.lost == got.incomplete == 1000 - m.frames  # the damaged ones, counted as lost
    assert got.crc_errors + got.resyncs >= sent.corrupted  # every flipped packet seen
    a, b = _imu(tmp_path / "clean.mcap", "upper_arm"), _imu(tmp_path / "bad.mcap", "upper_arm")
    idx = np.searchsorted(a.t, b.t)
    np.testing.assert_array_equal(a.t[idx], b.t)  # a sample keeps its place in time
    np.testing.assert_array_equal(b["angular_velocity"], a["angular_velocity"][idx])
    np.testing.assert_array_equal(b["linear_acceleration"], a["linear_acceleration"][idx])


def test_witmotion_packets_in_noise_are_found_in_any_chunking_and_the_last_sample_ends_the_stream():
    rng = np.random.default_rng(5)
    n = 40
    values = rng.integers(-32768, 32768, (n, 3, 4)).astype(np.int16)
    types = np.tile([wit.ACCELERATION, wit.ANGULAR_RATE, wit.MAGNETIC], n)
    packets = np.frombuffer(encode_packets(types, values.reshape(-1, 4)), np.uint8).reshape(n, 33)
    noise = [rng.integers(0, 255, rng.integers(0, 30)).astype(np.uint8) for _ in range(n)]
    for x in noise:
        x[x == wit.HEADER] = 1
    stream = b"".join(x.tobytes() + p.tobytes() for x, p in zip(noise, packets))
    for chunk in (1, 7, 64, len(stream)):
        p = WitMotionParser(rate_hz=50)
        s = Samples.concatenate([p.feed(stream[i:i + chunk]) for i in range(0, len(stream), chunk)] + [p.finish()])
        assert len(s) == n and p.crc_errors == 0 and p.skipped_bytes == sum(len(x) for x in noise)
        np.testing.assert_array_equal(s.acc, values[:, 0, :3] * wit.ACC_LSB)
        np.testing.assert_array_equal(s.gyro, values[:, 1, :3] * wit.GYRO_LSB)
        np.testing.assert_array_equal(s.mag, values[:, 2, :3].astype(float))
        np.testing.assert_array_equal(s.t_us, np.arange(n) * 20_000)


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=2000), st.integers(1, 64))
def test_no_byte_stream_crashes_the_device_parsers(data, chunk):
    for p in (WitMotionParser(), XIMU3Parser()):
        n = sum(len(p.feed(data[i:i + chunk])) for i in range(0, len(data), chunk)) + len(p.finish())
        assert n >= 0 and p.skipped_bytes + p.pending <= len(data)


# --- x-IMU3 ------------------------------------------------------------------------------------------------


def _oracle(path):
    """x-io's decoder on a file of bytes: (inertial (n, 7), magnetometer (m, 4), receive errors), the stamps
    modulo 2**32 as capture's clocks wrap (and before float64, which would round a flipped high bit's stamp)."""
    ximu3 = pytest.importorskip("ximu3", reason="x-io's ximu3 package (the test extra) decodes the bytes to check")
    inertial, magnetometer, errors = [], [], []
    c = ximu3.Connection(ximu3.FileConnectionConfig(str(path)))
    c.add_inertial_callback(lambda m: inertial.append(
        (m.timestamp % 2**32, m.gyroscope_x, m.gyroscope_y, m.gyroscope_z, m.accelerometer_x, m.accelerometer_y,
         m.accelerometer_z)))
    c.add_magnetometer_callback(lambda m: magnetometer.append((m.timestamp % 2**32, m.x, m.y, m.z)))
    c.add_receive_error_callback(errors.append)
    c.open()
    size = os.path.getsize(path)
    end = time.monotonic() + 20
    while c.get_statistics().data_total < size and time.monotonic() < end:
        time.sleep(0.02)
    time.sleep(0.2)  # the callbacks of the last bytes
    c.close()
    return np.array(inertial, float).reshape(-1, 7), np.array(magnetometer, float).reshape(-1, 4), len(errors)


def _ours(path):
    """Our decoder on the same bytes, in the oracle's terms."""
    p = XIMU3Parser()
    kind, stamp, vals = p.decode(open(path, "rb").read())
    t = (stamp % 2**32).astype(float)[:, None]
    return (np.hstack([t, vals.astype(np.float32)])[kind == 0],
            np.hstack([t, vals[:, :3].astype(np.float32)])[kind == 1], p.crc_errors)


@pytest.mark.parametrize("ascii", [False, True])
def test_ximu3_decoder_agrees_with_x_io_s_own_on_damaged_bytes(sim, tmp_path, ascii):
    path = tmp_path / "x.bin"
    sent = emulate_protocol(sim, path, protocol="ximu3", segment="forearm", ascii=ascii,
                            faults=Faults(junk_rate=0.03, bit_flip_rate=0.03, seed=3))
    assert sent.corrupted > 20 and sent.junk_bytes > 300
    oi, om, errors = _oracle(path)
    mi, mm, damaged = _ours(path)
    assert damaged == errors > 0  # the same messages rejected (junk lines, broken lengths and escapes)
    # message for message, value for value (both in float32, as sent)
    np.testing.assert_array_equal(np.array(sorted(mi.tolist())), np.array(sorted(oi.tolist())))
    np.testing.assert_array_equal(np.array(sorted(mm.tolist())), np.array(sorted(om.tolist())))


def test_ximu3_capture_keeps_every_intact_message_with_its_own_stamp(sim, tmp_path, runner, cli):
    r = runner.invoke(cli, ["emulate", str(sim), "--protocol", "ximu3", "--segment", "upper_arm", "--drop", "0.02",
                            "--bit-flips", "0.02", "--seed", "9", "-o", str(tmp_path / "x.bin")])
    assert r.exit_code == 0
    intact = int(re.match(r"sent (\d+) frames", r.stderr).group(1))
    r = runner.invoke(cli, ["capture", "--from-file", f"upper_arm={tmp_path / 'x.bin'}", "--protocol", "ximu3",
                            "-o", str(tmp_path / "x.mcap")])
    assert r.exit_code == 0, r.output
    src, got = _imu(sim, "upper_arm"), _imu(tmp_path / "x.mcap", "upper_arm")
    t0 = min(src.t[0], read_mcap(sim, None).topic("/upper_arm/mag").t[0])  # the device's first message
    idx = np.minimum(np.searchsorted(src.t - t0, got.t), len(src.t) - 1)  # replayed: the device's microseconds
    exact = np.flatnonzero((src.t[idx] - t0) == got.t)
    assert len(exact) >= intact  # each intact message at its own stamp (a flip may also hit a stamp)
    sent = (src["angular_velocity"][idx[exact]] / xi.GYRO_UNIT).astype(np.float32)
    same = (got["angular_velocity"][exact] / xi.GYRO_UNIT).astype(np.float32) == sent
    assert same.all(axis=1).sum() >= intact  # and its values (a flipped bit in a float passes: no checksum)
    mag_src, mag_got = read_mcap(sim, None).topic("/upper_arm/mag"), read_mcap(tmp_path / "x.mcap", None).topic("/upper_arm/mag")
    assert len(mag_got) >= 0.95 * len(mag_src)
    np.testing.assert_allclose(mag_got["magnetic_field"][:10] * XIMU3_AU_T, mag_src["magnetic_field"][:10], rtol=1e-6)


# --- live: ptys ----------------------------------------------------------------------------------------------


def _start(tmp_path, ports, *args, out="live.mcap"):
    """A capture on named ptys: (masters, slaves, process, output)."""
    pairs = [os.openpty() for _ in ports]
    spec = [a for seg, (_, s) in zip(ports, pairs) for a in ("--port", f"{seg}={os.ttyname(s)}")]
    proc = subprocess.Popen(["armtrack", "capture", *spec, *args, "-o", str(tmp_path / out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    for _, s in pairs:
        _opened(proc, os.ttyname(s))
    return [m for m, _ in pairs], [s for _, s in pairs], proc, tmp_path / out


def _paced(masters, streams, step=1000, pause=0.01):
    """Each stream to its pty, interleaved, a step at a time (a device's pace)."""
    for i in range(0, max(len(s) for s in streams), step):
        for m, s in zip(masters, streams):
            if i < len(s):
                os.write(m, s[i:i + step])
        time.sleep(pause)


def _close(*fds):
    for fd in fds:
        try:
            os.close(fd)
        except OSError:
            pass


@pytest.mark.parametrize("protocol", ["witmotion", "ximu3"])
def test_two_sensors_on_two_ports_are_one_recording(sim, tmp_path, protocol):
    streams, sent = [], {}
    for seg in ("upper_arm", "forearm"):
        path = tmp_path / f"{seg}.bin"
        report = emulate_protocol(sim, path, protocol=protocol, segment=seg,
                                  faults=Faults(junk_rate=0.02, bit_flip_rate=0.02, seed=len(seg)))
        sent[seg] = report.frames[seg]
        streams.append(path.read_bytes())
    rate = ["--rate", "100"] if protocol == "witmotion" else []  # an x-IMU3 stamps its messages itself
    masters, slaves, proc, out = _start(tmp_path, ["upper_arm", "forearm"], "--protocol", protocol, *rate)
    try:
        _paced(masters, streams)
        for s in slaves:
            _drained(s)
        proc.send_signal(2)
        _, err = proc.communicate(timeout=60)
    finally:
        _close(*masters, *slaves)
    assert proc.returncode == 0, err.decode()
    rec = read_mcap(out, None)
    for seg in ("upper_arm", "forearm"):
        n = len(rec.topic(f"/{seg}/imu"))
        assert (n == sent[seg]) if protocol == "witmotion" else (n >= sent[seg])  # x-IMU3: a flipped float passes
        assert np.all(np.diff(rec.topic(f"/{seg}/imu").t) > 0)
    assert b"upper_arm: " in err and b"forearm: " in err


def test_a_port_whose_device_goes_away_ends_the_capture_as_an_error_with_everything_kept(sim, tmp_path):
    streams = []
    for seg in ("upper_arm", "forearm"):
        emulate_protocol(sim, tmp_path / f"{seg}.bin", protocol="witmotion", segment=seg)
        streams.append((tmp_path / f"{seg}.bin").read_bytes()[: 44 * 300])  # 300 samples each
    masters, slaves, proc, out = _start(tmp_path, ["upper_arm", "forearm"], "--protocol", "witmotion",
                                        "--rate", "100")
    try:
        _paced(masters, streams)
        for s in slaves:
            _drained(s)
        _close(masters[1], slaves[1])  # the forearm's cable pulled
        _, err = proc.communicate(timeout=60)
    finally:
        _close(masters[0], slaves[0])
    assert proc.returncode == 1, err.decode()
    last = err.decode().splitlines()[-1]
    assert re.fullmatch(r"Error: the device on forearm \(/dev/pts/\d+\) went away during the capture \(.+\); "
                        r"everything received until then \(600 samples\) is in .+live\.mcap\. With --reconnect .+", last)
    rec = read_mcap(out, None)  # a valid, indexed file with both sensors' samples
    assert len(rec.topic("/upper_arm/imu")) == len(rec.topic("/forearm/imu")) == 300


@pytest.mark.parametrize("sent_as, expected", [
    ("ximu3", "they decode as --protocol ximu3: give that"),
    ("noise", "they decode as no protocol, the mark of a wrong --baud (given 115200; a witmotion device usually "
              "runs at 9600 (factory) or 115200)")])
def test_bytes_that_do_not_decode_are_an_error_in_about_two_seconds(sim, tmp_path, sent_as, expected):
    if sent_as == "ximu3":
        emulate_protocol(sim, tmp_path / "x.bin", protocol="ximu3", segment="forearm")
        data = (tmp_path / "x.bin").read_bytes()[:20000]
    else:
        data = np.random.default_rng(2).integers(0, 256, 20000).astype(np.uint8).tobytes()
        data = data.replace(b"\x55", b"\x00")
    masters, slaves, proc, out = _start(tmp_path, ["forearm"], "--protocol", "witmotion", "--baud", "115200")
    try:
        t0 = time.monotonic()
        _paced(masters, [data], step=400, pause=0.01)
        _, err = proc.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        _close(*masters, *slaves)
    assert proc.returncode == 1
    line = err.decode().strip().splitlines()[-1]
    assert line.startswith("Error: bytes arrive on forearm (/dev/pts/") and expected in line, line
    assert "none decoded as --protocol witmotion in 2 s" in line
    assert took < 10 and not out.exists()  # nothing was recorded, so no file


def test_a_witmotion_whose_rate_is_not_the_one_given_is_an_error(sim, tmp_path):
    emulate_protocol(sim, tmp_path / "w.bin", protocol="witmotion", segment="forearm")
    masters, slaves, proc, out = _start(tmp_path, ["forearm"], "--protocol", "witmotion")  # --rate: the factory 10 Hz
    try:
        _paced(masters, [(tmp_path / "w.bin").read_bytes()[: 44 * 500]], step=44 * 10, pause=0.1)  # 100 Hz
        _, err = proc.communicate(timeout=30)
    finally:
        _close(*masters, *slaves)
    assert proc.returncode == 1
    last = err.decode().strip().splitlines()[-1]
    assert re.fullmatch(r"Error: samples arrive on forearm \(/dev/pts/\d+\) at about (\d+) Hz, but their stamps follow "
                        r"--rate 10 Hz .+; everything received until then \(\d+ samples\) is in .+", last), last
    assert 80 <= int(re.search(r"about (\d+) Hz", last).group(1)) <= 110
    assert len(read_mcap(out, None).topic("/forearm/imu")) > 250  # what came is kept


def _configure(sim, tmp_path, protocol, reply=b"", n_bytes=4400):
    """A capture --configure --rate 100 on a pty: (the bytes it wrote to the device, its stderr)."""
    masters, slaves, proc, out = _start(tmp_path, ["forearm"], "--protocol", protocol, "--rate", "100",
                                        "--configure", "--duration", "3")
    emulate_protocol(sim, tmp_path / "d.bin", protocol=protocol, segment="forearm")
    try:
        time.sleep(0.5)
        wrote = os.read(masters[0], 4096)
        _paced(masters, [reply + (tmp_path / "d.bin").read_bytes()[:n_bytes]])
        _, err = proc.communicate(timeout=30)
    finally:
        _close(*masters, *slaves)
    assert proc.returncode == 0, err.decode()
    return wrote, err.decode()


def test_configure_writes_the_device_s_commands_and_says_what_it_set(sim, tmp_path):
    wrote, err = _configure(sim, tmp_path, "witmotion")
    # unlock; output content 0x51..0x54 (RSW bits 1-4); rate 100 Hz (RRATE 0x09); save
    assert wrote == bytes.fromhex("FFAA6988B5" "FFAA021E00" "FFAA030900" "FFAA000000")
    assert "rate 100 Hz (RRATE = 0x09)" in err and "configured forearm (/dev/pts/" in err


def test_configure_an_ximu3_reads_its_acknowledgements(sim, tmp_path):
    ack = b'{"inertial_message_rate_divisor":4}\r\n{"magnetometer_message_rate_divisor":1}\r\n{"apply":null}\r\n'
    wrote, err = _configure(sim, tmp_path, "ximu3", reply=ack, n_bytes=8000)
    assert wrote.split(b"\r\n")[:3] == [b'{"inertial_message_rate_divisor":4}', b'{"magnetometer_message_rate_divisor":1}',
                                        b'{"apply":null}']
    assert "acknowledged: inertial_message_rate_divisor = 4, magnetometer_message_rate_divisor = 1" in err, err


def test_device_bad_inputs(sim, tmp_path, runner, cli):
    out = str(tmp_path / "o.mcap")
    cases = [
        (["--port", "/dev/a", "--port", "/dev/b"], "with several --port values, name each one's segment"),
        (["--port", "forearm=/dev/a", "--port", "forearm=/dev/b"], "--port names a segment twice"),
        (["--port", "/dev/a", "--protocol", "witmotion"], "a witmotion stream is one sensor: name its segment"),
        (["--port", "/dev/a", "--configure"], "--configure: --protocol armtrack has nothing to configure"),
        (["--port", "forearm=/dev/a", "--protocol", "witmotion", "--configure", "--rate", "33"],
         "a WitMotion sensor has no output rate of 33 Hz"),
        (["--port", "forearm=/dev/a", "--protocol", "ximu3", "--configure", "--rate", "30"],
         "an x-IMU3 sends inertial messages at 400 Hz divided by a whole number"),
        (["--port", "upper_arm=/dev/does-not-exist", "--protocol", "ximu3"], "cannot open /dev/does-not-exist"),
        (["--port", "/dev/a", "--rate", "100"], "--rate: armtrack's frames carry their device's time"),
        (["--port", "forearm=/dev/a", "--protocol", "ximu3", "--rate", "100"], "--rate without --configure"),
        (["--from-file", "forearm=x.bin", "--protocol", "witmotion", "--configure"], "--configure sets a live device"),
    ]
    for args, message in cases:
        r = runner.invoke(cli, ["capture", *args, "-o", out])
        assert r.exit_code == 1 and r.stderr.startswith("Error: ") and message in r.stderr, (args, r.stderr)
    assert not os.path.exists(out)
