"""``armtrack capture``: device frames to MCAP, every valid frame kept, every anomaly accounted for.

Frames are parsed as they arrive (:class:`armtrack.formats.wire_binary.FrameParser`), split by
module id into the segments of the device profile, and written as ``/<segment>/imu``,
``/<segment>/mag`` (the frames with a new field sample), ``/<segment>/imu/saturated`` (a count on a
rail) and ``/armtrack/log`` (each sequence gap, unknown module, and a summary of rejected bytes).

Time: the device's microsecond clock is unwrapped per module (it wraps after 71.6 min) and the
header stamps are ``start + device time``; ``start`` is the host clock when the first frame
arrived (a live port) or ``start_ns`` (0 for a replayed file unless given). Sequence numbers are
unwrapped per module; a jump of k means k - 1 frames were lost, a repeat is a duplicate and
dropped.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.wire_profile import FULL_SCALE, WireProfile
from armtrack.formats.output import atomic_output
from armtrack.formats.provenance import PROVENANCE, provenance
from armtrack.formats.wire_binary import FLAG_MAG_FRESH, FrameParser, Frames
from armtrack.formats.writer import McapWriter

READ_SIZE = 1 << 16
#: gaps logged one by one; beyond, one summary line
MAX_GAP_LOGS = 1000


@dataclass
class ModuleSummary:
    frames: int = 0
    lost: int = 0
    gaps: int = 0
    duplicates: int = 0
    saturated: int = 0
    duration_s: float = 0.0


@dataclass
class CaptureReport:
    modules: dict[str, ModuleSummary] = field(default_factory=dict)
    crc_errors: int = 0
    resyncs: int = 0
    skipped_bytes: int = 0
    unknown_modules: dict[int, int] = field(default_factory=dict)
    bytes_read: int = 0
    unplugged: str | None = None  # the device went away during the capture (what the port said)

    def to_text(self) -> str:
        lines = []
        for seg, m in self.modules.items():
            lines.append(f"{seg}: {m.frames} frames over {m.duration_s:.2f} s, {m.lost} lost in {m.gaps} gaps, "
                         f"{m.duplicates} duplicates, {m.saturated} saturated")
        lines.append(f"rejected: {self.crc_errors} CRC errors, {self.resyncs} resyncs ({self.skipped_bytes} bytes "
                     f"skipped) of {self.bytes_read} bytes read")
        for mid, n in sorted(self.unknown_modules.items()):
            lines.append(f"unknown module id {mid}: {n} frames (not in the device profile; kept out of the file)")
        if self.unplugged:
            lines.append(f"the device went away ({self.unplugged}); everything received until then is in the file")
        return "\n".join(lines)


def read_stream(source, parser: FrameParser, report: CaptureReport) -> list[Frames]:
    """Every frame of a file or stdin ('-'), read in chunks."""
    if str(source) == "-":
        f = sys.stdin.buffer
        close = False
    else:
        try:
            f = open(source, "rb")
        except FileNotFoundError:
            raise ArmtrackError(f"{source} does not exist") from None
        except OSError as e:
            raise ArmtrackError(f"cannot read {source}: {e.strerror}") from None
        close = True
    parts = []
    try:
        while True:
            chunk = f.read(READ_SIZE)
            if not chunk:
                break
            report.bytes_read += len(chunk)
            parts.append(parser.feed(chunk))
    finally:
        if close:
            f.close()
    return parts


def _unwrap(values: np.ndarray, modulus: int) -> np.ndarray:
    """Counters that wrap at ``modulus``, unwrapped to int64 (each step taken as the forward one)."""
    v = values.astype(np.int64)
    steps = np.diff(v) % modulus
    return np.concatenate([[v[0]], v[0] + np.cumsum(steps)]) if len(v) else v


def _log(t_ns: int, msg: str, level: int = 30) -> dict:
    return {"stamp": {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)}, "level": level,
            "name": "armtrack.capture", "msg": msg}


def write_capture(frames: Frames, output, wire: WireProfile, report: CaptureReport, start_ns: int = 0,
                  arguments: dict | None = None) -> None:
    """The parsed frames as an MCAP file (or '-'), with the log of what went wrong."""
    if not len(frames):
        raise ArmtrackError("no valid frame was received: check --protocol and the device profile, and that the "
                            f"device is sending ({report.bytes_read} bytes read, {report.crc_errors} CRC errors)")
    logs: list[dict] = []
    log_t: list[int] = []
    with atomic_output(output) as f:
        w = McapWriter(f)
        for mid in sorted(set(np.unique(frames.module).tolist()) - set(wire.modules)):
            report.unknown_modules[mid] = int((frames.module == mid).sum())
        for mid, seg in sorted(wire.modules.items()):
            sel = frames.module == mid
            if not sel.any():
                continue
            seq = _unwrap(frames.sequence[sel], 1 << 16)
            t_us = _unwrap(frames.t_us[sel], 1 << 32)
            step = np.diff(seq)
            keep = np.r_[True, step > 0]  # a repeated sequence number is a duplicate
            seq, t_us = seq[keep], t_us[keep]
            counts, flags = frames.counts[sel][keep], frames.flags[sel][keep]
            t_ns = start_ns + t_us * 1000
            order_ok = np.all(np.diff(t_ns) > 0)
            if not order_ok:
                # a device clock that went back: keep every frame, in arrival order, stamps made increasing
                t_ns = np.maximum.accumulate(t_ns) + np.arange(len(t_ns))
                logs.append(_log(int(t_ns[0]), f"{seg}: the device clock went back; stamps were made increasing"))
                log_t.append(int(t_ns[0]))
            gyro, acc, mag = wire.to_si(counts)
            saturated = ((counts[:, :6] >= FULL_SCALE - 1) | (counts[:, :6] <= -FULL_SCALE)).any(axis=1)
            gaps = np.flatnonzero(np.diff(seq) > 1)
            summary = ModuleSummary(len(seq), int((np.diff(seq)[gaps] - 1).sum()) if len(gaps) else 0, len(gaps),
                                    int((~keep).sum()), int(saturated.sum()), float((t_ns[-1] - t_ns[0]) / 1e9))
            report.modules[seg] = summary
            for g in gaps[:MAX_GAP_LOGS]:
                logs.append(_log(int(t_ns[g + 1]), f"{seg}: {int(seq[g + 1] - seq[g] - 1)} frames lost after "
                                                   f"sequence {int(seq[g]) % 65536}"))
                log_t.append(int(t_ns[g + 1]))
            if len(gaps) > MAX_GAP_LOGS:
                logs.append(_log(int(t_ns[-1]), f"{seg}: {len(gaps) - MAX_GAP_LOGS} more gaps not listed"))
                log_t.append(int(t_ns[-1]))
            cov = np.zeros((len(t_ns), 9))
            cov[:, 0] = -1.0  # sensor_msgs/Imu: no orientation estimate in raw data
            w.write_topic(f"/{seg}/imu", "sensor_msgs/msg/Imu",
                          {"t": t_ns, "angular_velocity": gyro, "linear_acceleration": acc,
                           "orientation_covariance": cov}, frame_id=seg)
            fresh = (flags & FLAG_MAG_FRESH) != 0
            if fresh.any():
                w.write_topic(f"/{seg}/mag", "sensor_msgs/msg/MagneticField",
                              {"t": t_ns[fresh], "magnetic_field": mag[fresh]}, frame_id=seg)
            if saturated.any():
                w.write_topic(f"/{seg}/imu/saturated", "armtrack_msgs/msg/BoolStamped",
                              {"t": t_ns, "data": saturated}, frame_id=seg)
        if not report.modules:
            raise ArmtrackError(f"frames came only from module ids {sorted(report.unknown_modules)}, which the device "
                                f"profile does not map to segments (it maps {wire.modules})")
        first = min(int(start_ns), *(log_t or [int(start_ns)]))
        for mid, n in report.unknown_modules.items():
            logs.append(_log(first, f"{n} frames from unknown module id {mid} were left out"))
            log_t.append(first)
        if report.crc_errors or report.resyncs:
            logs.append(_log(first, f"{report.crc_errors} frames failed their CRC; {report.resyncs} resyncs skipped "
                                    f"{report.skipped_bytes} bytes"))
            log_t.append(first)
        if logs:
            order = np.argsort(log_t, kind="stable")
            w.write_messages("/armtrack/log", "rcl_interfaces/msg/Log", [logs[i] for i in order],
                             np.asarray(log_t, np.int64)[order])
        w.add_metadata("armtrack.capture", {k: str(v) for k, v in {
            "frames": sum(m.frames for m in report.modules.values()), "crc_errors": report.crc_errors,
            "resyncs": report.resyncs, "bytes_read": report.bytes_read}.items()})
        w.add_metadata(PROVENANCE, provenance("capture", arguments or {}, {}))
        w.finish()


def capture_file(source, output, wire: WireProfile | None = None, start_ns: int = 0,
                 arguments: dict | None = None) -> CaptureReport:
    """Replay recorded bytes (a file, or '-' for stdin) into ``output``."""
    wire = wire or WireProfile.from_device("paper")
    if str(source) != "-" and os.path.isdir(str(source)):
        raise ArmtrackError(f"{source} is a folder; --from-file takes a file of recorded bytes")
    parser = FrameParser()
    report = CaptureReport()
    frames = Frames.concatenate(read_stream(source, parser, report))
    report.crc_errors, report.resyncs, report.skipped_bytes = parser.crc_errors, parser.resyncs, parser.skipped_bytes
    report.skipped_bytes += parser.pending  # a frame cut off at the end of the recording
    write_capture(frames, output, wire, report, start_ns, arguments)
    return report


def capture_port(port: str, output, wire: WireProfile | None = None, *, baud: int = 921600,
                 duration_s: float | None = None, max_frames: int | None = None, arguments: dict | None = None,
                 status=None) -> CaptureReport:
    """Read a serial port until ``duration_s``, ``max_frames``, Ctrl-C or SIGTERM, then write ``output``.

    An unplugged device ends the capture with what was received written, and the report says so.
    ``status(report_text)`` is called about once a second (the command's live status line).
    """
    import signal
    import time

    try:
        import serial
    except ImportError:  # pragma: no cover - pyserial is a dependency
        raise ArmtrackError("capture from a port needs pyserial: pip install pyserial") from None
    wire = wire or WireProfile.from_device("paper")
    try:
        dev = serial.Serial(port, baud, timeout=0.05)
    except (serial.SerialException, OSError) as e:
        raise ArmtrackError(f"cannot open {port}: {e}; check the cable, the port name "
                            f"(ls /dev/serial/by-id/) and that no other program holds it") from None
    parser = FrameParser()
    report = CaptureReport()
    parts: list[Frames] = []
    stop = {"why": None}

    def on_term(signum, frame):
        stop["why"] = "SIGTERM"

    previous = signal.signal(signal.SIGTERM, on_term)
    start_ns = None
    t_start = time.monotonic()
    last_status = t_start
    n_frames = 0
    unplugged = None
    try:
        while stop["why"] is None:
            try:
                chunk = dev.read(4096)
            except (serial.SerialException, OSError) as e:
                unplugged = str(e)
                break
            if chunk:
                if start_ns is None:
                    start_ns = time.time_ns()
                report.bytes_read += len(chunk)
                frames = parser.feed(chunk)
                parts.append(frames)
                n_frames += len(frames)
            now = time.monotonic()
            if status is not None and now - last_status >= 1.0:
                status(f"{n_frames} frames, {parser.crc_errors} CRC errors, {parser.resyncs} resyncs, "
                       f"{now - t_start:.0f} s")
                last_status = now
            if duration_s is not None and now - t_start >= duration_s:
                break
            if max_frames is not None and n_frames >= max_frames:
                break
    except KeyboardInterrupt:
        stop["why"] = "Ctrl-C"
    finally:
        signal.signal(signal.SIGTERM, previous)
        dev.close()
    report.crc_errors, report.resyncs, report.skipped_bytes = parser.crc_errors, parser.resyncs, parser.skipped_bytes
    frames = Frames.concatenate(parts)
    if unplugged is not None and not len(frames):
        raise ArmtrackError(f"{port} went away before any frame arrived ({unplugged}): is the device plugged in "
                            f"and sending?")
    write_capture(frames, output, wire, report, start_ns or 0, arguments)
    if unplugged is not None:
        report.unplugged = unplugged
    return report
