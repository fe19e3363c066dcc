"""armtrack capture and emulate: frames, faults, a live pty, signals, an unplugged device, and fuzzing."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from pty_wait import wait_until_open

from armtrack.device.wire_profile import WireProfile
from armtrack.pipeline.capture.emulate import Faults, emulate, frame_stream
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.wire.binary import FRAME_SIZE, FrameParser, crc16_ccitt, encode_frames


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    d = tmp_path_factory.mktemp("capture")
    r = CliRunner().invoke(cli, ["simulate", "--motion", "fast", "--duration", "10", "--seed", "3", "-q",
                                 "-o", str(d / "sim.mcap")])
    assert r.exit_code == 0
    return d


def _frames(n, seed=0):
    rng = np.random.default_rng(seed)
    counts = rng.integers(-32768, 32768, (n, 9)).astype(np.int16)
    data = encode_frames(np.where(np.arange(n) % 2, 2, 1), np.arange(n) % 65536, np.arange(n) * 5000, np.arange(n) % 2,
                         counts)
    return data, counts


def test_crc_check_value_and_frame_size():
    assert crc16_ccitt(b"123456789") == 0x29B1
    data, _ = _frames(3)
    assert len(data) == 3 * FRAME_SIZE == 93 and data[:3] == b"\xa5\x5a\x1a"


def test_every_valid_frame_sent_is_in_the_file_in_count_and_content(simulated, runner, cli):
    d = simulated
    r = runner.invoke(cli, ["emulate", str(d / "sim.mcap"), "-o", str(d / "clean.bin")])
    assert r.exit_code == 0 and r.stderr.startswith("sent 2000 frames (upper_arm 1000, forearm 1000), 62000 bytes")
    r = runner.invoke(cli, ["capture", "--from-file", str(d / "clean.bin"), "--protocol", "binary", "-o", str(d / "cap.mcap")])
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines() == [
        "upper_arm: 1000 frames over 9.99 s, 0 lost in 0 gaps, 0 duplicates, 0 saturated",
        "forearm: 1000 frames over 9.99 s, 0 lost in 0 gaps, 0 duplicates, 0 saturated",
        "rejected: 0 CRC errors, 0 resyncs (0 bytes skipped) of 62000 bytes read"]
    src, cap = read_mcap(d / "sim.mcap", None), read_mcap(d / "cap.mcap", None)
    for seg in ("upper_arm", "forearm"):
        a, b = src.topic(f"/{seg}/imu"), cap.topic(f"/{seg}/imu")
        np.testing.assert_array_equal(b.t - b.t[0], a.t - a.t[0])
        # the simulator's 16-bit ADC and the frame's int16 counts have the same LSB: exact
        np.testing.assert_array_equal(b["angular_velocity"], a["angular_velocity"])
        np.testing.assert_array_equal(b["linear_acceleration"], a["linear_acceleration"])
        ma, mb = src.topic(f"/{seg}/mag"), cap.topic(f"/{seg}/mag")
        assert len(mb) == len(ma)
        wire = WireProfile.from_device("paper")
        np.testing.assert_allclose(mb["magnetic_field"], ma["magnetic_field"], atol=wire.mag_lsb / 2)


def test_faults_are_rejected_counted_and_resynchronised(simulated, runner, cli):
    d = simulated
    faults = Faults(junk_rate=0.05, bit_flip_rate=0.03, drop_rate=0.02, seed=7)
    sent = emulate(d / "sim.mcap", d / "bad.bin", faults=faults)
    from armtrack.pipeline.capture.run import capture_file

    got = capture_file(d / "bad.bin", d / "bad.mcap")
    assert sent.junk_bytes > 1000 and sent.corrupted > 30 and sent.dropped > 20
    for seg, m in got.modules.items():
        assert m.frames == sent.frames[seg]  # every intact frame, no corrupted one
    lost = sum(m.lost for m in got.modules.values())
    assert lost == sent.dropped + sent.corrupted  # dropped and corrupted frames show as gaps
    # a flipped bit in the length byte is a resync, anywhere else a CRC error
    assert got.crc_errors <= sent.corrupted and got.crc_errors >= 0.9 * sent.corrupted
    assert got.resyncs >= got.crc_errors
    rec = read_mcap(d / "bad.mcap", None)
    logs = rec.topic("/armtrack/log")
    assert len(logs) == sum(m.gaps for m in got.modules.values()) + 1
    # the clean frames' content survives the faults
    clean = read_mcap(d / "sim.mcap", None).topic("/forearm/imu")
    cap = rec.topic("/forearm/imu")
    idx = np.searchsorted(clean.t - clean.t[0], cap.t - cap.t[0])
    np.testing.assert_array_equal(cap["angular_velocity"], clean["angular_velocity"][idx])


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=3000))
def test_no_byte_stream_crashes_the_parser(data):
    p = FrameParser()
    frames = p.feed(data)
    assert len(frames) * FRAME_SIZE + p.skipped_bytes + p.pending == len(data)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=80).filter(lambda b: b"\xa5" not in b), min_size=1, max_size=12),
       st.integers(1, 64))
def test_valid_frames_in_noise_are_all_found_in_any_chunking(noise, chunk):
    data, counts = _frames(len(noise), seed=len(noise))
    stream = b"".join(n + data[i * FRAME_SIZE:(i + 1) * FRAME_SIZE] for i, n in enumerate(noise))
    p = FrameParser()
    parts = [p.feed(stream[i:i + chunk]) for i in range(0, len(stream), chunk)]
    got = np.concatenate([f.counts for f in parts])
    np.testing.assert_array_equal(got, counts)
    assert p.crc_errors == 0 and p.skipped_bytes == sum(len(n) for n in noise)


def test_capture_bad_inputs(tmp_path, runner, cli):
    out = tmp_path / "cap.mcap"
    r = runner.invoke(cli, ["capture", "-o", str(out)])
    assert r.exit_code == 1 and "give either --port (a live device) or --from-file (recorded bytes)" in r.stderr
    r = runner.invoke(cli, ["capture", "--from-file", str(tmp_path / "none.bin"), "-o", str(out)])
    assert r.exit_code == 1 and "none.bin does not exist" in r.stderr
    garbage = tmp_path / "garbage.bin"
    garbage.write_bytes(bytes(np.random.default_rng(1).integers(0, 256, 5000).astype(np.uint8)))
    r = runner.invoke(cli, ["capture", "--from-file", str(garbage), "-o", str(out)])
    assert r.exit_code == 1 and r.stderr.startswith("Error: no valid frame was received: check --protocol")
    stranger = tmp_path / "stranger.bin"
    stranger.write_bytes(encode_frames(np.full(10, 9), np.arange(10), np.arange(10) * 1000, np.zeros(10),
                                       np.zeros((10, 9), np.int16)))
    r = runner.invoke(cli, ["capture", "--from-file", str(stranger), "-o", str(out)])
    assert r.exit_code == 1 and "frames came only from module ids [9]" in r.stderr
    r = runner.invoke(cli, ["capture", "--port", "/dev/does-not-exist", "-o", str(out)])
    assert r.exit_code == 1 and r.stderr.startswith("Error: cannot open /dev/does-not-exist")
    assert not out.exists()


# --- a live device on a pty --------------------------------------------------------------------------------


def _capture_on_pty(tmp_path, *args):
    master, slave = os.openpty()
    name = os.ttyname(slave)
    out = tmp_path / "live.mcap"
    proc = subprocess.Popen(["armtrack", "capture", "--port", name, *args, "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    _opened(proc, name)
    return master, slave, proc, out


def _opened(proc, tty: str, timeout: float = 30.0) -> None:
    """Wait until the capture holds the port open (:func:`pty_wait.wait_until_open`)."""
    if not wait_until_open(proc, tty, timeout):
        time.sleep(1.5)  # no /proc: as before


def _write_paced(master, data, frames_per_write=40, pause=0.01):
    step = FRAME_SIZE * frames_per_write
    for i in range(0, len(data), step):
        os.write(master, data[i:i + step])
        time.sleep(pause)


def _drained(slave, timeout=20.0):
    """Wait until the capture has read every byte written to the pty (a loaded machine reads late)."""
    import fcntl
    import struct
    import termios

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if struct.unpack("i", fcntl.ioctl(slave, termios.FIONREAD, b"\0\0\0\0"))[0] == 0:
            break
        time.sleep(0.05)
    time.sleep(0.3)  # and parsed it


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_live_capture_over_a_pty_ends_cleanly_on_a_signal(simulated, tmp_path, sig):
    data, module, _, _ = frame_stream(simulated / "sim.mcap", WireProfile.from_device("paper"))
    master, slave, proc, out = _capture_on_pty(tmp_path)
    try:
        _write_paced(master, data)
        _drained(slave)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, err.decode()
    rec = read_mcap(out, None)  # valid and indexed
    assert len(rec.topic("/upper_arm/imu")) + len(rec.topic("/forearm/imu")) == len(module)
    assert b"upper_arm: 1000 frames" in err


def test_live_capture_stops_at_max_frames_and_reports_an_unplugged_device(simulated, tmp_path):
    data, module, _, _ = frame_stream(simulated / "sim.mcap", WireProfile.from_device("paper"))
    master, slave, proc, out = _capture_on_pty(tmp_path)
    try:
        _write_paced(master, data[: FRAME_SIZE * 600])
        _drained(slave)
        os.close(slave)
        os.close(master)  # the device is unplugged
        _, err = proc.communicate(timeout=60)
    except BaseException:
        proc.kill()
        raise
    # the file holds everything; the command says what happened as an error, for a script to see
    assert proc.returncode == 1, err.decode()
    assert b"the device went away" in err and b"everything received until then is in the file" in err
    assert re.fullmatch(r"Error: the device on /dev/pts/\d+ went away during the capture \(.+\); everything received "
                        r"until then \(600 frames\) is in .+live\.mcap\. With --reconnect .+", err.decode().splitlines()[-1])
    rec = read_mcap(out, None)
    assert len(rec.topic("/upper_arm/imu")) + len(rec.topic("/forearm/imu")) == 600


def test_kill_9_then_recover_loses_at_most_the_flush_interval(simulated, tmp_path, runner, cli):
    data, module, _, _ = frame_stream(simulated / "sim.mcap", WireProfile.from_device("paper"))
    rate = 200  # frames per second, both modules
    master, slave, proc, out = _capture_on_pty(tmp_path, "--flush-interval", "0.5")
    sent = 0
    try:
        t0 = time.monotonic()
        while sent < 800:  # 4 s
            os.write(master, data[sent * FRAME_SIZE:(sent + 20) * FRAME_SIZE])
            sent += 20
            delay = t0 + sent / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        proc.kill()  # SIGKILL: no chance to finish the file
        proc.wait(timeout=30)
    finally:
        os.close(master)
        os.close(slave)
    with pytest.raises(Exception):
        read_mcap(out, None)  # no summary, no footer
    fixed = tmp_path / "fixed.mcap"
    r = runner.invoke(cli, ["recover", str(out), "-o", str(fixed)])
    assert r.exit_code == 0, r.output
    rec = read_mcap(fixed, None)
    got = len(rec.topic("/upper_arm/imu")) + len(rec.topic("/forearm/imu"))
    assert sent - (0.5 + 0.3) * rate <= got <= sent
    imu = rec.topic("/upper_arm/imu")
    np.testing.assert_array_equal(np.diff(imu.t), 10_000_000)  # the frames kept are whole and in order


def test_reconnect_continues_in_the_same_file(simulated, tmp_path):
    data, _, _, _ = frame_stream(simulated / "sim.mcap", WireProfile.from_device("paper"))
    link = tmp_path / "device"
    m1, s1 = os.openpty()
    os.symlink(os.ttyname(s1), link)
    out = tmp_path / "re.mcap"
    proc = subprocess.Popen(["armtrack", "capture", "--port", str(link), "--reconnect", "--flush-interval", "0.5",
                             "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    try:
        _opened(proc, os.ttyname(s1))
        _write_paced(m1, data[: FRAME_SIZE * 400])
        _drained(s1)
        m2, s2 = os.openpty()  # the device's next life: another pty, so that its open can be told apart
        # unplugged: its name goes first, so that the capture cannot open the pty number it leaves
        # (another process's next pty, on a shared machine: once read as 1,760 frames too many)
        os.unlink(link)
        os.close(s1)
        os.close(m1)
        time.sleep(1.0)
        os.symlink(os.ttyname(s2), link)  # plugged in again, under the same name
        _opened(proc, os.ttyname(s2))  # bytes written before the capture opens it again are flushed unseen
        _write_paced(m2, data[FRAME_SIZE * 400: FRAME_SIZE * 800])
        _drained(s2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        os.close(m2)
        os.close(s2)
    except BaseException:
        proc.kill()
        raise
    assert proc.returncode == 0, err.decode()
    rec = read_mcap(out, None)
    assert len(rec.topic("/upper_arm/imu")) + len(rec.topic("/forearm/imu")) == 800
    logs = np.atleast_1d(rec.topic("/armtrack/log").strings["msg"]).tolist()
    assert any("and came back after" in m for m in logs), logs


# --- the CSV line protocol ----------------------------------------------------------------------------------


def test_csv_protocol_round_trip_and_junk_lines(simulated, tmp_path, runner, cli):
    from armtrack.pipeline.capture.run import capture_file

    d = simulated
    r = runner.invoke(cli, ["emulate", str(d / "sim.mcap"), "--protocol", "csv", "-o", str(tmp_path / "clean.txt")])
    assert r.exit_code == 0
    first = (tmp_path / "clean.txt").read_text().splitlines()[0].split(",")
    assert len(first) == 12 and first[:3] == ["1", "0", "0"]
    got = capture_file(tmp_path / "clean.txt", tmp_path / "clean.mcap", protocol="csv")
    assert got.crc_errors == 0 and {m.frames for m in got.modules.values()} == {1000}
    src, cap = read_mcap(d / "sim.mcap", None), read_mcap(tmp_path / "clean.mcap", None)
    for seg in ("upper_arm", "forearm"):
        np.testing.assert_array_equal(cap.topic(f"/{seg}/imu")["angular_velocity"],
                                      src.topic(f"/{seg}/imu")["angular_velocity"])
    sent = emulate(d / "sim.mcap", tmp_path / "bad.txt", faults=Faults(junk_rate=0.05, drop_rate=0.02, seed=5),
                   protocol="csv")
    got = capture_file(tmp_path / "bad.txt", tmp_path / "bad.mcap", protocol="csv")
    assert {seg: m.frames for seg, m in got.modules.items()} == sent.frames
    assert sum(m.lost for m in got.modules.values()) == sent.dropped
    assert got.crc_errors > 50 and "lines that did not parse" in got.to_text()


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=2000), st.integers(1, 50))
def test_no_byte_stream_crashes_the_line_parser(data, chunk):
    from armtrack.formats.wire.csv_lines import LineParser

    p = LineParser()
    n = sum(len(p.feed(data[i:i + chunk])) for i in range(0, len(data), chunk))
    assert n >= 0 and p.skipped_bytes + p.pending <= len(data)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.text(alphabet="abc ,-;xyz", max_size=30), min_size=1, max_size=10))
def test_valid_lines_between_garbage_lines_are_all_found(garbage):
    from armtrack.formats.wire.csv_lines import LineParser, encode_lines

    n = len(garbage)
    counts = np.random.default_rng(n).integers(-32768, 32768, (n, 9))
    good = encode_lines(np.ones(n, int), np.arange(n), np.arange(n) * 10, counts).split(b"\n")[:-1]
    stream = b"".join(g.encode() + b"\n" + line + b"\n" for g, line in zip(garbage, good))
    frames = LineParser().feed(stream)
    np.testing.assert_array_equal(frames.counts, counts)


def test_split_by_duration_and_size_loses_nothing(simulated, tmp_path, runner, cli):
    d = simulated
    runner.invoke(cli, ["emulate", str(d / "sim.mcap"), "-o", str(tmp_path / "clean.bin")])
    r = runner.invoke(cli, ["capture", "--from-file", str(tmp_path / "clean.bin"), "--split-duration", "3",
                            "-q", "-o", str(tmp_path / "part.mcap")])
    assert r.exit_code == 0, r.output
    parts = sorted(tmp_path.glob("part_*.mcap"))
    assert len(parts) >= 3 and parts[0].name == "part_000.mcap"
    recs = [read_mcap(p, None) for p in parts]
    for r_ in recs[:-1]:  # a part ends at the first flush past its limit
        t_part = r_.topic("/upper_arm/imu").t
        assert 3.0 <= (t_part[-1] - t_part[0]) / 1e9 < 4.0
    t = np.concatenate([r_.topic("/forearm/imu").t for r_ in recs])
    np.testing.assert_array_equal(np.diff(t), 10_000_000)  # every frame, once, in order
    assert len(t) == 1000
    r = runner.invoke(cli, ["capture", "--from-file", str(tmp_path / "clean.bin"), "--split-size", "0.02",
                            "-q", "-o", str(tmp_path / "size.mcap")])
    assert r.exit_code == 0
    sizes = sorted(tmp_path.glob("size_*.mcap"))
    assert len(sizes) >= 3 and sum(len(read_mcap(p, None).topic("/upper_arm/imu")) for p in sizes) == 1000
    r = runner.invoke(cli, ["capture", "--from-file", str(tmp_path / "clean.bin"), "--split-size", "1", "-o", "-"])
    assert r.exit_code == 1 and "need a file name, not stdout" in r.stderr


def test_host_clock_follows_a_drifting_device_clock_smoothly():
    from armtrack.device.host_clock import HostClock

    rng = np.random.default_rng(11)
    device = np.arange(0, 120, 0.01)  # 120 s at 100 Hz
    drift = 200e-6  # the device's crystal 200 ppm slow against the host
    origin = 1_700_000_000 * 10**9
    true_host = origin + np.rint((0.05 + device * (1 + drift)) * 1e9).astype(np.int64)
    arrival = true_host + (rng.exponential(2e-3, len(device)) * 1e9).astype(np.int64)
    clock = HostClock()
    stamps = []
    for batch in np.array_split(np.arange(len(device)), 120):  # one read a second
        for i in batch[::10]:
            clock.observe(device[i], int(arrival[i]))
        stamps.append(clock.map(device[batch]))
    stamps = np.concatenate(stamps)
    step = np.diff(stamps)
    assert (step > 0).all() and np.abs(step - 10_000_000).max() < 10_000  # smooth: within 10 us of 10 ms
    assert abs(clock.drift - drift) < 30e-6
    late = slice(len(device) // 2, None)
    assert np.abs(stamps[late] - true_host[late]).max() < 5e6  # within 5 ms of the host's clock
