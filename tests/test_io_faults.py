"""I/O faults: a full disk, a failing medium, no permission, a broken pipe, in every stage.

A capture that meets a full disk keeps every whole chunk it wrote, closes the file where space
allows, and says what it kept; the kept samples are checked one by one against the frames sent.
Every other stage names the fault in one ``Error:`` line and leaves no file behind.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from armtrack.pipeline.capture.run import CaptureFaultError, capture_file
from armtrack.formats.io_faults import io_fault
from armtrack.formats.mcap.reader import read_mcap
from armtrack.device.wire_profile import WireProfile
from faulty_disk import FaultyDisk, armtrack_command
from test_capture import _opened

SEGMENTS = ("upper_arm", "forearm")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A fused and a kinematics file, the frames of a 60 s session, and their clean capture."""
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    d = tmp_path_factory.mktemp("faults")
    runner = CliRunner()
    for args in (["simulate", "--motion", "fast", "--duration", "60", "--rate", "200", "--seed", "4", "-q",
                  "-o", d / "sim.mcap"],
                 ["fuse", d / "sim.mcap", "-q", "-o", d / "fused.mcap"],
                 ["kinematics", d / "fused.mcap", "-q", "-o", d / "arm.mcap"],
                 ["emulate", d / "sim.mcap", "-o", d / "frames.bin"],
                 ["capture", "--from-file", d / "frames.bin", "-q", "-o", d / "clean.mcap"]):
        r = runner.invoke(cli, [str(a) for a in args])
        assert r.exit_code == 0, r.output
    (d / "cal.json").write_bytes(read_mcap(d / "sim.mcap", ()).attachment("truth_calibration.json").data)
    return d


def _clean(session):
    rec = read_mcap(session / "clean.mcap", None)
    return {seg: rec.topic(f"/{seg}/imu") for seg in SEGMENTS}


def _assert_prefix_of_sent(kept_file, clean):
    """Every kept frame is a sent frame, in order from the first: sample by sample."""
    rec = read_mcap(kept_file, None)
    kept = 0
    for seg in SEGMENTS:
        got, sent = rec.topic(f"/{seg}/imu"), clean[seg]
        n = len(got)
        assert 0 < n <= len(sent)
        np.testing.assert_array_equal(got.t, sent.t[:n])
        np.testing.assert_array_equal(got["angular_velocity"], sent["angular_velocity"][:n])
        np.testing.assert_array_equal(got["linear_acceleration"], sent["linear_acceleration"][:n])
        kept += n
    return kept


def _listing(folder):
    return sorted(os.listdir(folder))


# --- capture: keep what was recorded ---------------------------------------------------------------------------


@pytest.mark.parametrize("free", [1_200_000, 1_900_000, 2_300_000])
def test_capture_onto_a_full_disk_keeps_every_whole_chunk_as_a_valid_file(session, tmp_path, free):
    out = tmp_path / "cap.mcap"
    with FaultyDisk(tmp_path, free), pytest.raises(CaptureFaultError) as e:
        capture_file(session / "frames.bin", out, WireProfile.from_device("paper"))
    message = str(e.value)
    assert message.startswith(f"capture stopped: no space left on the device holding {out}. Kept ")
    assert f"in {out}, closed as a valid MCAP file. Free some space, or write to another disk with -o" in message
    assert _listing(tmp_path) == ["cap.mcap"]  # no hidden temporary beside it
    kept = _assert_prefix_of_sent(out, _clean(session))
    assert f"Kept {kept} of 24000 frames received (upper_arm " in message
    rec = read_mcap(out, None)
    assert {n for n, _ in rec.metadata} >= {"armtrack.capture", "armtrack.provenance", "armtrack.capture.stopped"}
    from mcap.reader import make_reader  # the reference reader agrees, CRCs checked

    with open(out, "rb") as f:
        assert sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages()) == sum(
            len(rec.topic(t)) for t in rec.topics)


def test_capture_with_no_room_for_the_index_is_left_for_recover(session, tmp_path, runner, cli):
    out = tmp_path / "cap.mcap"
    disk = FaultyDisk(tmp_path, 1_200_000)
    real_tail = None

    from armtrack.formats.mcap import writer as writer_module

    real_tail = writer_module.McapWriter.tail_after

    def huge_tail(self, mark, **kind):  # not even a footer fits in what the cut frees
        return real_tail(self, mark, **kind) + b"\0" * (disk.free + 10_000_000)

    writer_module.McapWriter.tail_after = huge_tail
    try:
        with disk, pytest.raises(CaptureFaultError) as e:
            capture_file(session / "frames.bin", out, WireProfile.from_device("paper"))
    finally:
        writer_module.McapWriter.tail_after = real_tail
    assert (f"in {out}, cut after its last whole chunk, with no room for its index: 'armtrack recover {out} "
            f"-o FIXED.mcap' completes it") in str(e.value)
    with pytest.raises(Exception):
        read_mcap(out, None)
    r = runner.invoke(cli, ["recover", str(out), "-o", str(tmp_path / "fixed.mcap")])
    assert r.exit_code == 0, r.output
    kept = _assert_prefix_of_sent(tmp_path / "fixed.mcap", _clean(session))
    assert f"Kept {kept} of " in str(e.value)


def test_capture_with_no_room_for_one_frame_leaves_no_file(session, tmp_path):
    with FaultyDisk(tmp_path, 5_000), pytest.raises(CaptureFaultError) as e:
        capture_file(session / "frames.bin", tmp_path / "cap.mcap", WireProfile.from_device("paper"))
    assert str(e.value) == (f"capture stopped: no space left on the device holding {tmp_path / 'cap.mcap'}; not one "
                            f"frame could be written, so no file was left. Free some space, or write to another disk "
                            f"with -o")
    assert _listing(tmp_path) == []


def test_capture_onto_a_failing_medium_says_to_recover_once_it_is_back(session, tmp_path, runner, cli):
    out = tmp_path / "cap.mcap"
    with FaultyDisk(tmp_path, 1_200_000, mode="eio"), pytest.raises(CaptureFaultError) as e:
        capture_file(session / "frames.bin", out, WireProfile.from_device("paper"))
    message = str(e.value)
    assert message.startswith("capture stopped: an input/output error while writing ")
    assert f"once the medium is back, 'armtrack recover {out} -o FIXED.mcap' completes the last file" in message
    r = runner.invoke(cli, ["recover", str(out), "-o", str(tmp_path / "fixed.mcap")])
    assert r.exit_code == 0, r.output
    _assert_prefix_of_sent(tmp_path / "fixed.mcap", _clean(session))


def test_split_capture_keeps_its_complete_parts_and_the_torn_one(session, tmp_path):
    out = tmp_path / "cap.mcap"
    with FaultyDisk(tmp_path, 1_500_000), pytest.raises(CaptureFaultError) as e:
        capture_file(session / "frames.bin", out, WireProfile.from_device("paper"), split_bytes=400_000)
    parts = _listing(tmp_path)
    assert parts == [f"cap_{i:03d}.mcap" for i in range(len(parts))] and len(parts) >= 3
    assert f"in {len(parts)} parts, {tmp_path / parts[0]} to {tmp_path / parts[-1]}, the last one closed as a valid" \
           f" MCAP file without its index, for lack of room ('armtrack recover {tmp_path / parts[-1]} -o FIXED.mcap' " \
           f"adds one)" in str(e.value)
    clean, seen = _clean(session), {seg: 0 for seg in SEGMENTS}
    for name in parts:  # each part valid, and together the sent frames from the first, in order
        rec = read_mcap(tmp_path / name, None)
        for seg in SEGMENTS:
            got = rec.topic(f"/{seg}/imu")
            np.testing.assert_array_equal(got.t, clean[seg].t[seen[seg]:seen[seg] + len(got)])
            np.testing.assert_array_equal(got["angular_velocity"],
                                          clean[seg]["angular_velocity"][seen[seg]:seen[seg] + len(got)])
            seen[seg] += len(got)
    assert f"Kept {sum(seen.values())} of " in str(e.value)


def test_capture_command_prints_one_error_line_with_what_was_kept(session, tmp_path):
    out = tmp_path / "cap.mcap"
    env = dict(os.environ, ARMTRACK_FAULTY_DISK=f"enospc:1500000:{tmp_path}")
    p = subprocess.run(armtrack_command("capture", "--from-file", str(session / "frames.bin"), "-o", str(out)),
                       capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: capture stopped: no space left on the device holding")
    assert "Traceback" not in p.stderr
    _assert_prefix_of_sent(out, _clean(session))


def test_live_capture_on_a_pty_stops_reading_at_a_full_disk_and_keeps_what_it_wrote(session, tmp_path):
    from armtrack.pipeline.capture.emulate import frame_stream

    data, module, _, _ = frame_stream(session / "sim.mcap", WireProfile.from_device("paper"))
    master, slave = os.openpty()
    os.set_blocking(master, False)
    out = tmp_path / "live.mcap"
    env = dict(os.environ, ARMTRACK_FAULTY_DISK=f"enospc:700000:{tmp_path}")
    proc = subprocess.Popen(armtrack_command("capture", "--port", os.ttyname(slave), "--flush-interval", "0.2",
                                             "-o", str(out)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            cwd=tmp_path)
    try:
        _opened(proc, os.ttyname(slave))
        sent = 0
        step = 31 * 200
        while sent < len(data) and proc.poll() is None:
            try:
                sent += os.write(master, data[sent:sent + step])
            except BlockingIOError:
                pass
            time.sleep(0.02)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
        os.close(slave)
    err = err.decode()
    assert proc.returncode == 1, err
    assert err.strip().splitlines()[-1].startswith(f"Error: capture stopped: no space left on the device holding {out}")
    assert "closed as a valid MCAP file" in err and " UTC, " in err  # a live capture's stamps are clock times
    rec = read_mcap(out, None)
    clean = _clean(session)
    for seg in SEGMENTS:  # stamps are the host's here: compare the samples, in order from the first
        got = rec.topic(f"/{seg}/imu")
        assert len(got) > 100
        np.testing.assert_array_equal(got["angular_velocity"], clean[seg]["angular_velocity"][:len(got)])
        np.testing.assert_array_equal(got["linear_acceleration"], clean[seg]["linear_acceleration"][:len(got)])


# --- every other stage: one plain line, nothing left behind ------------------------------------------------------


def _stage_commands(d, out):
    return {
        "fuse": ["fuse", d / "sim.mcap", "-q", "-o", out / "f.mcap"],
        "calibrate apply": ["calibrate", "apply", d / "sim.mcap", "--cal", d / "cal.json", "-o", out / "c.mcap"],
        "kinematics": ["kinematics", d / "fused.mcap", "-q", "-o", out / "k.mcap"],
        "report": ["report", d / "arm.mcap", "-q", "-o", out / "rep"],
        "export csv": ["export", d / "sim.mcap", "--topic", "/upper_arm/imu", "-o", out / "t.csv"],
        "export parquet": ["export", d / "sim.mcap", "--topic", "/upper_arm/imu", "--format", "parquet",
                           "-o", out / "t.parquet"],
        "simulate": ["simulate", "--duration", "20", "-q", "-o", out / "s.mcap"],
    }


def _target(args):
    return str(args[args.index("-o") + 1])


STAGES = ["fuse", "calibrate apply", "kinematics", "report", "export csv", "export parquet", "simulate"]


@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("mode,free,expect", [
    ("enospc", 20_000, "no space left on the device holding {path}; free some space, or write to another disk with -o"),
    ("eio", 20_000, "an input/output error while writing {path}: the disk or card is failing or was removed; "
                    "check the medium (dmesg), and copy what is on it to a safe disk"),
    ("eacces", 0, "permission denied writing {path}; check its permissions and its folder's (ls -ld), or use "
                  "another path"),
    ("erofs", 0, "{path} is on a read-only file system; write to another folder with -o"),
])
def test_every_stage_names_the_fault_in_one_line_and_leaves_nothing(session, tmp_path, runner, cli, stage, mode,
                                                                    free, expect):
    args = [str(a) for a in _stage_commands(session, tmp_path)[stage]]
    with FaultyDisk(tmp_path, free, mode) as disk:
        r = runner.invoke(cli, args)
    assert r.exit_code == 1, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), r.stderr
    assert expect.format(path=_target(args)) in lines[0]
    assert "bug" not in lines[0]
    assert disk.faults >= 1
    assert _listing(tmp_path) == []  # no output, no temporary file, no half-written folder


def test_quota_too_many_open_files_and_a_long_name_are_named(session, tmp_path, runner, cli):
    args = ["fuse", str(session / "sim.mcap"), "-q", "-o", str(tmp_path / "f.mcap")]
    with FaultyDisk(tmp_path, 20_000, errno_=errno.EDQUOT):
        r = runner.invoke(cli, args)
    assert r.exit_code == 1 and "the disk quota is used up where" in r.stderr
    with FaultyDisk(tmp_path, 0, "emfile"):
        r = runner.invoke(cli, ["report", str(session / "arm.mcap"), "-q", "-o", str(tmp_path / "rep")])
    assert r.exit_code == 1 and "too many open files while writing" in r.stderr and "ulimit -n" in r.stderr
    long_name = tmp_path / ("x" * 300 + ".mcap")  # a real ENAMETOOLONG from the file system
    r = runner.invoke(cli, ["fuse", str(session / "sim.mcap"), "-q", "-o", str(long_name)])
    assert r.exit_code == 1 and r.stderr.startswith(f"Error: the name {long_name} is too long for the file system")
    assert _listing(tmp_path) == []


def test_reading_faults_are_named_too(tmp_path):
    e = io_fault(OSError(errno.EIO, "Input/output error"), "in.mcap", writing=False)
    assert str(e) == ("an input/output error while reading in.mcap: the disk or card is failing or was removed; "
                      "check the medium (dmesg), and copy what is on it to a safe disk")
    e = io_fault(OSError(errno.EACCES, "Permission denied"), "in.mcap", writing=False)
    assert str(e).startswith("permission denied reading in.mcap;")


def _without_root_override():
    """Run as root without the right to ignore permissions (as a user is), or as the user we are."""
    if os.geteuid() != 0:
        return []
    if not shutil.which("setpriv"):
        pytest.skip("root without setpriv: permissions cannot be made to bite")
    caps = "-dac_override,-dac_read_search"
    return ["setpriv", f"--inh-caps={caps}", f"--bounding-set={caps}"]


def test_a_read_only_folder_is_refused_for_real(session, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        p = subprocess.run(_without_root_override() + [sys.executable, "-m", "armtrack.cli.main", "fuse",
                                                       str(session / "sim.mcap"), "-q", "-o", str(locked / "f.mcap")],
                           capture_output=True, text=True, timeout=120, cwd=tmp_path)
    finally:
        locked.chmod(0o755)
    assert p.returncode == 1
    assert p.stderr == (f"Error: permission denied writing {locked / 'f.mcap'}; check its permissions and its "
                        f"folder's (ls -ld), or use another path\n")
    assert os.listdir(locked) == []


def test_a_file_size_limit_is_named_not_a_bug(session, tmp_path):
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))  # Python ignores SIGXFSZ: writes get EFBIG

    p = subprocess.run([sys.executable, "-m", "armtrack.cli.main", "fuse", str(session / "sim.mcap"), "-q", "-o",
                        str(tmp_path / "f.mcap")], capture_output=True, text=True, timeout=120, preexec_fn=limit,
                       cwd=tmp_path)
    assert p.returncode == 1
    assert p.stderr.startswith(f"Error: {tmp_path / 'f.mcap'} would be larger than the file system or the file-size "
                               f"limit (ulimit -f) allows")
    assert _listing(tmp_path) == []


# --- a broken pipe is a quiet exit --------------------------------------------------------------------------------


@pytest.mark.parametrize("args", [
    ["export", "{d}/sim.mcap", "--topic", "/upper_arm/imu", "-o", "-"],
    ["fuse", "{d}/sim.mcap", "-q", "-o", "-"],
    ["calibrate", "apply", "{d}/sim.mcap", "--cal", "{d}/cal.json", "-o", "-"],
])
def test_a_reader_that_goes_away_ends_the_command_quietly(session, args):
    cmd = [sys.executable, "-m", "armtrack.cli.main"] + [a.format(d=session) for a in args]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=session)
    p.stdout.read(100)  # `| head -c 100`
    p.stdout.close()
    err = p.stderr.read()
    p.wait(timeout=120)
    assert p.returncode == 141  # 128 + SIGPIPE, as a unix tool killed by it
    assert err == b""


def test_a_write_back_error_met_behind_the_writes_is_not_lost(tmp_path, monkeypatch):
    """The output's pages go to the disk while it is written (SyncBehind); the kernel reports a
    write-back error only once, so the one met there must fail the output, not vanish."""
    from armtrack.formats import output
    from armtrack.formats.io_faults import IoFaultError

    monkeypatch.setattr(output.SyncBehind, "STEP", 1 << 16)
    monkeypatch.setattr(output.SyncBehind, "POLL_S", 0.001)

    def failing(fd):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(output.os, "fdatasync", failing)
    target = tmp_path / "out.bin"
    with pytest.raises(IoFaultError) as caught:
        with output.atomic_output(target) as f:
            f.write(b"x" * (1 << 18))
            f.flush()
            time.sleep(0.2)  # the hand-over meets the fault
    assert "out.bin" in str(caught.value)
    assert list(tmp_path.iterdir()) == []
    # and without a fault the hand-overs happen, and the file is whole
    calls = []
    monkeypatch.setattr(output.os, "fdatasync", lambda fd: calls.append(fd))
    with output.atomic_output(target) as f:
        f.write(b"y" * (1 << 18))
        f.flush()
        time.sleep(0.2)
    assert calls and target.read_bytes() == b"y" * (1 << 18)
