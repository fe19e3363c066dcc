"""``armtrack capture``: device frames to MCAP, every valid frame kept, every anomaly accounted for.

One code path for every protocol: the bytes of each port (:mod:`armtrack.pipeline.capture.ports`,
one reader per port) go through their protocol's parser (:mod:`armtrack.formats.wire.protocols`)
into :class:`~armtrack.formats.wire.samples.Samples`, and one :class:`CaptureWriter` splits them by
module id into the segments of the device profile and writes ``/<segment>/imu``,
``/<segment>/mag`` (the frames with a new field sample), ``/<segment>/imu/saturated`` (a count on a
rail) and ``/armtrack/log`` (each sequence gap, unknown module, and a summary of rejected bytes).

Time: the device's microsecond clock is unwrapped per module (it wraps after 71.6 min) and the
header stamps are ``start + device time``; ``start`` is the host clock when the first frame
arrived (a live port, with the drift of the device's clock against the host's estimated as frames
arrive: :mod:`armtrack.device.host_clock`) or ``start_ns`` (0 for a replayed file unless given). Sequence numbers are
unwrapped per module; a jump of k means k - 1 frames were lost, a repeat is a duplicate and
dropped. A live capture writes its file as it goes (:class:`CaptureWriter`, flushed every
``flush_interval_s``); a replay writes each file under a hidden name, renamed when complete.
A write fault (a full disk, a failing card) stops the capture with every whole chunk kept.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.device.host_clock import HostClock
from armtrack.device.wire_profile import WireProfile
from armtrack.formats.io_faults import describe, io_fault, is_broken_pipe
from armtrack.formats.mcap.log_records import log_record
from armtrack.formats.mcap.provenance import PROVENANCE, provenance
from armtrack.formats.mcap.salvage import Salvaged, close_after_fault
from armtrack.formats.mcap.schemas import no_orientation_covariance
from armtrack.formats.wire.protocols import RELATIVE_FIELD, canonical, make_parser
from armtrack.formats.wire.samples import Samples
from armtrack.pipeline.capture.configure import acknowledged, configure_bytes
from armtrack.pipeline.capture.ports import SNIFF_BYTES, PortGone, PortReader, PortSpec, nothing_decoded, port_wire
from armtrack.formats.mcap.writer import McapWriter, WriterSettings, Written

READ_SIZE = 1 << 16
#: s a live port's bytes gather between two reads, without a live view: each read costs its
#: parse and host-clock step whatever it holds (a read per 5 ms burst took 24 % of a core for two
#: sensors at 200 Hz, against 5 % in 50 ms reads), and the kernel's 4 KB line buffer holds 44 ms
#: of a 921600-baud line, so 20 ms (1.8 KB) loses nothing; with a live view, see LIVE_READ_PERIOD_S
READ_PERIOD_S = 0.02
#: s between two reads with a live view: each read wakes the loop and costs its parse and clock
#: steps whatever it holds (0.3-0.4 ms of CPU, cold caches), and a USB serial adapter hands bytes
#: over every millisecond; the view pushes each read's samples as they come
#: (:data:`armtrack.pipeline.live.capture.PUSH_INTERVAL_S` is shorter), so this is the view's wait
#: for a frame, at most (bench_live, two sensors at 200 Hz, quiet machine: reads every 4 ms, the
#: capture's loop 8 % of a core; every 10 ms 5-7 %, 26-31 % for the whole capture, p99 latency
#: 7-8 ms; every 12 ms 23-26 % and 9-11 ms)
LIVE_READ_PERIOD_S = 0.012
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
    field_samples: int = 0


@dataclass
class CaptureReport:
    modules: dict[str, ModuleSummary] = field(default_factory=dict)
    crc_errors: int = 0
    resyncs: int = 0
    skipped_bytes: int = 0
    unknown_modules: dict[int, int] = field(default_factory=dict)
    bytes_read: int = 0
    unplugged: str | None = None  # the device went away during the capture (what the port said)
    protocol: str = "armtrack"
    rejected: str = "CRC errors"  # what the protocol's damage is called
    incomplete: int = 0  # WitMotion: samples that lost their acceleration or angular-rate packet
    implausible: int = 0  # x-IMU3: messages whose stamp jumped away from both neighbours (a flipped bit)
    configured: list[str] = field(default_factory=list)  # what --configure set, per port

    @property
    def unit(self) -> str:
        """What one IMU sample is called: armtrack's modules send frames, other devices samples."""
        return "frames" if self.protocol in ("armtrack", "csv") else "samples"

    def to_text(self) -> str:
        lines = []
        for seg, m in self.modules.items():
            field_samples = "" if self.unit == "frames" else f", {m.field_samples} field samples"
            lines.append(f"{seg}: {m.frames} {self.unit} over {m.duration_s:.2f} s, {m.lost} lost in {m.gaps} gaps, "
                         f"{m.duplicates} duplicates, {m.saturated} saturated{field_samples}")
        lines.append(f"rejected: {self.crc_errors} {self.rejected}, {self.resyncs} resyncs ({self.skipped_bytes} bytes "
                     f"skipped) of {self.bytes_read} bytes read")
        if self.incomplete:
            lines.append(f"{self.incomplete} samples lost a damaged acceleration or angular-rate packet (left out)")
        if self.implausible:
            lines.append(f"{self.implausible} messages had a stamp more than 1 s away from both neighbours, a flipped "
                         f"bit (left out)")
        for mid, n in sorted(self.unknown_modules.items()):
            lines.append(f"unknown module id {mid}: {n} frames (not in the device profile; kept out of the file)")
        lines.extend(self.configured)
        if self.unplugged:
            lines.append(f"the device went away ({self.unplugged}); everything received until then is in the file")
        return "\n".join(lines)

    def count_rejected(self, parsers) -> None:
        """The parsers' counts of what they rejected, summed over the ports."""
        parsers = list(parsers)
        self.crc_errors = sum(p.crc_errors for p in parsers)
        self.resyncs = sum(p.resyncs for p in parsers)
        self.skipped_bytes = sum(p.skipped_bytes for p in parsers)
        self.incomplete = sum(getattr(p, "incomplete", 0) for p in parsers)
        self.implausible = sum(getattr(p, "implausible", 0) for p in parsers)


class WrappingCounter:
    """A counter that wraps at ``modulus``, unwrapped across batches (each step the forward one)."""

    def __init__(self, modulus: int):
        self.modulus = modulus
        self.raw: int | None = None
        self.value = 0

    def unwrap(self, values: np.ndarray) -> np.ndarray:
        v = values.astype(np.int64)
        if not len(v):
            return v
        if self.raw is None:
            self.raw, self.value = int(v[0]), int(v[0])
        steps = np.empty(len(v), np.int64)  # np.diff(np.r_[raw, v]) without np.r_'s cost (a live view's every push)
        steps[0] = v[0] - self.raw
        np.subtract(v[1:], v[:-1], out=steps[1:])
        steps %= self.modulus
        out = np.cumsum(steps)
        out += self.value
        self.raw, self.value = int(v[-1]), int(out[-1])
        return out


class CaptureEndedError(ArmtrackError):
    """A live capture ended by a fault of its input (a device gone, bytes that do not decode) after
    writing what it received: ``report`` says what that was."""

    def __init__(self, message: str, report: "CaptureReport"):
        super().__init__(message)
        self.report = report


class CaptureFaultError(ArmtrackError):
    """A write fault stopped the capture; the message says what was kept, where, and what to do."""


class CaptureWriter:
    """Frames to topics, batch after batch, with the state that spans batches (counters, gaps),
    into ``output`` or, with a split size or duration, into numbered parts (``raw_000.mcap``, ...).

    ``add(frames)`` converts a batch; ``flush()`` puts what was added on disk (chunks, synced) and
    starts a new part when the current one is full; ``finish()`` writes the log, the metadata and
    the summary of the last part. With ``atomic``, each part is written under a hidden name and
    takes its own when it is complete (a replay); otherwise under its own name as it goes (a live
    capture, so that ``armtrack recover`` finds it after a crash).

    Nothing recorded is thrown away. When a write fails (a full disk, a failing medium), the part
    being written keeps every whole chunk and is closed as a valid file where space allows
    (:mod:`armtrack.formats.mcap.salvage`), earlier parts stay complete, and :class:`CaptureFaultError`
    says what was kept; ``close_after_failure()`` does the same after any other failure. Only a
    part that holds not one frame is removed.
    """

    def __init__(self, output, wire: WireProfile, report: CaptureReport, start_ns: int = 0,
                 split_bytes: int | None = None, split_s: float | None = None, atomic: bool = False,
                 host_clocks: dict | None = None):
        if (split_bytes or split_s) and str(output) == "-":
            raise ArmtrackError("--split-size and --split-duration need a file name, not stdout")
        self.output, self.wire, self.report, self.start_ns = output, wire, report, int(start_ns)
        self.split_bytes, self.split_s, self.atomic = split_bytes, split_s, atomic
        self.seq = {mid: WrappingCounter(1 << 16) for mid in wire.modules}
        self.clock = {mid: WrappingCounter(1 << 32) for mid in wire.modules}
        self.last_seq: dict[int, int] = {}
        self.last_t: dict[int, int] = {}
        self.last_track_t: dict = {}  # (module id, IMU samples or field samples) -> the last stamp written
        self.first_t: dict[int, int] = {}
        self.logs: list[tuple[int, dict]] = []
        self.gap_logs = 0
        self.w: McapWriter | None = None
        self._file = None
        self._name: str | None = None  # the current part's file: its own name, or a hidden one (atomic)
        self._part_start_t: int | None = None
        self.parts: list[str] = []  # the parts begun, by their own names
        self.closed: list[Written] = []  # what each complete part holds
        self.arguments: dict = {}
        self._rotate = False  # the current part is full: the next frames start a new one
        self._described = False  # the current part has its metadata records
        # live: per module id a HostClock (device time to host time); replay: start_ns + device time
        self.host_clocks = host_clocks

    def _part_path(self) -> str:
        if not (self.split_bytes or self.split_s):
            return str(self.output)
        stem, ext = os.path.splitext(str(self.output))
        return f"{stem}_{len(self.parts):03d}{ext or '.mcap'}"

    def _to_stdout(self) -> bool:
        return str(self.output) == "-"

    def _writer(self) -> McapWriter:
        if self._rotate and self.w is not None:
            self._close_part()
        self._rotate = False
        if self.w is None:
            if self._to_stdout():
                self._file = sys.stdout.buffer
            else:
                path = self._part_path()
                name = path
                if self.atomic:
                    folder, base = os.path.split(path)
                    name = os.path.join(folder, f".{base}.{os.getpid()}.tmp")
                try:
                    self._file = open(name, "wb")
                except OSError as e:
                    raise self._stopped(e, path) from None
                self.parts.append(path)
                self._name = name
            # interleaved chunks: a file cut short by a fault keeps whole stretches of every sensor
            self.w = McapWriter(self._file, WriterSettings(group_topics=False))
            self._part_start_t = None
            self._described = False
        return self.w

    def _note(self, t_ns: int, msg: str) -> None:
        self.logs.append((int(t_ns), log_record(t_ns, msg, "armtrack.capture")))

    def add(self, samples: Samples) -> None:
        for mid in np.unique(samples.module).tolist():
            if mid not in self.wire.modules:
                self.report.unknown_modules[mid] = self.report.unknown_modules.get(mid, 0) + int((samples.module == mid).sum())
        for mid, seg in sorted(self.wire.modules.items()):
            sel = samples.module == mid
            if sel.any():
                self._add_module(mid, seg, samples.select(sel))

    def _add_module(self, mid, seg, s: Samples) -> None:
        imu = np.flatnonzero(s.imu)
        seq = np.zeros(len(s), np.int64)
        seq[imu] = self.seq[mid].unwrap(s.sequence[imu])
        t_us = self.clock[mid].unwrap(s.t_us)
        previous = self.last_seq.get(mid)
        m = self.report.modules.setdefault(seg, ModuleSummary())
        if len(imu):  # an IMU sample whose sequence number does not go forward is a duplicate
            repeat = imu[np.diff(np.r_[seq[imu[0]] - 1 if previous is None else previous, seq[imu]]) <= 0]
            m.duplicates += len(repeat)
            keep = np.ones(len(s), bool)
            keep[repeat] = False
            s, seq, t_us = s.select(keep), seq[keep], t_us[keep]
        if not len(s):
            return
        w = self._writer()  # before any log line of these samples: they belong to this part
        if self.host_clocks is not None:
            t_ns = self.host_clocks[mid].map(t_us / 1e6)
        else:
            t_ns = self.start_ns + t_us * 1000
        imu = s.imu
        for is_imu, rows in ((True, imu), (False, ~imu)):  # IMU samples, and field samples of their own (x-IMU3)
            if rows.any():
                t_ns[rows] = self._increasing(t_ns[rows], (mid, is_imu), seg)
        seq_imu, t_imu = seq[imu], t_ns[imu]
        if len(seq_imu):
            steps = np.diff(np.r_[seq_imu[0] - 1 if previous is None else previous, seq_imu])
            gaps = np.flatnonzero(steps > 1)
            m.gaps += len(gaps)
            m.lost += int((steps[gaps] - 1).sum())
            for g in gaps:
                if self.gap_logs < MAX_GAP_LOGS:
                    self._note(t_imu[g], f"{seg}: {int(steps[g] - 1)} {self.report.unit} lost before sequence "
                                         f"{int(seq_imu[g]) % 65536}")
                self.gap_logs += 1
            self.last_seq[mid] = int(seq_imu[-1])
        m.frames += len(seq_imu)
        m.saturated += int(s.saturated.sum())
        m.field_samples += int(s.mag_fresh.sum())
        self.first_t.setdefault(mid, int(t_ns.min()))
        self.last_t[mid] = max(int(t_ns.max()), self.last_t.get(mid, int(t_ns.max())))
        m.duration_s = (self.last_t[mid] - self.first_t[mid]) / 1e9
        if self._part_start_t is None:
            self._part_start_t = int(t_ns[0])
        if len(t_imu):
            w.write_topic(f"/{seg}/imu", "sensor_msgs/msg/Imu",
                          {"t": t_imu, "angular_velocity": s.gyro[imu], "linear_acceleration": s.acc[imu],
                           "orientation_covariance": no_orientation_covariance(len(t_imu))}, frame_id=seg)
        if s.mag_fresh.any():
            w.write_topic(f"/{seg}/mag", "sensor_msgs/msg/MagneticField",
                          {"t": t_ns[s.mag_fresh], "magnetic_field": s.mag[s.mag_fresh]}, frame_id=seg)
        if s.saturated.any():
            w.write_topic(f"/{seg}/imu/saturated", "armtrack_msgs/msg/BoolStamped",
                          {"t": t_ns[s.saturated], "data": s.saturated[s.saturated]}, frame_id=seg)

    def _increasing(self, t_ns: np.ndarray, track, seg: str) -> np.ndarray:
        """A track's stamps after the last ones written; a device clock that went back keeps every sample,
        in arrival order, its stamps made increasing (and said so)."""
        last_t = self.last_track_t.get(track)
        if np.any(np.diff(np.r_[-np.inf if last_t is None else last_t, t_ns]) <= 0):
            floor = np.maximum.accumulate(np.maximum(t_ns, (last_t if last_t is not None else t_ns[0] - 1) + 1))
            t_ns = floor + np.arange(len(t_ns))
            self._note(t_ns[0], f"{seg}: the device clock went back; stamps were made increasing")
        self.last_track_t[track] = int(t_ns[-1])
        return t_ns

    def flush(self, sync: bool = True) -> None:
        """What was added, on disk; a new part next when this one is full."""
        if self.w is None:
            return
        try:
            self.w.flush()
            if sync and not self._to_stdout():
                os.fsync(self._file.fileno())
        except OSError as e:
            raise self._stopped(e) from None
        full = self.split_bytes is not None and self.w.position >= self.split_bytes
        if self.split_s is not None and self._part_start_t is not None and self.last_t:
            full |= (max(self.last_t.values()) - self._part_start_t) / 1e9 >= self.split_s
        self._rotate |= full

    def _describe_part(self) -> None:
        """The capture's metadata and provenance records, into the current part (once)."""
        r = self.report
        values = {"frames": sum(m.frames for m in r.modules.values()), "crc_errors": r.crc_errors,
                  "resyncs": r.resyncs, "bytes_read": r.bytes_read, "part": len(self.parts) - 1,
                  "protocol": r.protocol}
        if r.protocol not in ("armtrack", "csv"):
            values.update(field_samples=sum(m.field_samples for m in r.modules.values()), incomplete=r.incomplete,
                          implausible_stamps=r.implausible)
        self.w.add_metadata("armtrack.capture", {k: str(v) for k, v in values.items()})
        self.w.add_metadata(PROVENANCE, provenance("capture", self.arguments, {}))
        self._described = True

    def _close_part(self) -> None:
        try:
            if self.logs:
                self.logs.sort(key=lambda x: x[0])
                self.w.write_messages("/armtrack/log", "rcl_interfaces/msg/Log", [m for _, m in self.logs],
                                      np.array([t for t, _ in self.logs], np.int64))
                self.logs = []
            self._describe_part()
            self.w.finish()
            if self._to_stdout():
                self._file.flush()
            else:
                os.fsync(self._file.fileno())
                self._file.close()
                if self._name != self.parts[-1]:
                    os.replace(self._name, self.parts[-1])
        except OSError as e:
            raise self._stopped(e) from None
        self.closed.append(self.w.written())
        self.w = self._file = self._name = None

    def finish(self, arguments: dict | None = None) -> None:
        r = self.report
        self.arguments = arguments or {}
        if not r.modules or not any(m.frames for m in r.modules.values()):
            if r.unknown_modules:
                raise ArmtrackError(f"frames came only from module ids {sorted(r.unknown_modules)}, which the device "
                                    f"profile does not map to segments (it maps {self.wire.modules})")
            raise ArmtrackError("no valid frame was received: check --protocol and the device profile, and that the "
                                f"device is sending ({r.bytes_read} bytes read, {r.crc_errors} CRC errors)")
        first = min(self.first_t.values())
        last = max(self.last_t.values())
        if self.gap_logs > MAX_GAP_LOGS:
            self._note(last, f"{self.gap_logs - MAX_GAP_LOGS} more gaps not listed")
        for mid, n in r.unknown_modules.items():
            self._note(first, f"{n} frames from unknown module id {mid} were left out")
        if r.crc_errors or r.resyncs:
            self._note(last, f"{r.crc_errors} frames failed their check; {r.resyncs} resyncs skipped {r.skipped_bytes} bytes")
        if r.unplugged:
            self._note(last, f"the device went away: {r.unplugged}")
        if r.protocol in RELATIVE_FIELD and any(m.field_samples for m in r.modules.values()):
            self._note(first, f"mag: the field is in {RELATIVE_FIELD[r.protocol]}, kept as recorded, not tesla")
        self._rotate = False  # a full last part takes the final log lines all the same
        self._writer()
        self._close_part()

    # --- when it goes wrong --------------------------------------------------------------------

    def close_after_failure(self) -> None:
        """After an exception that was not a write fault: keep what the current part holds whole."""
        self._salvage("stopped by an error")

    def _salvage(self, reason: str) -> Salvaged | None:
        """End the current part after a failure: its whole chunks kept (a valid file where space allows),
        under its own name; removed only if it holds not one frame."""
        if self.w is None or self._to_stdout():
            self.w = self._file = None
            return None
        if not self._described:
            self._describe_part()
        w, f, name, path = self.w, self._file, self._name, self.parts[-1]
        self.w = self._file = self._name = None
        w.add_metadata("armtrack.capture.stopped", {"reason": reason})
        s = close_after_fault(w, f, name)
        if s.known and not _frames(s.kept):
            with contextlib.suppress(OSError):
                os.unlink(name)
            self.parts.pop()
            return None
        if name != path:
            try:
                os.replace(name, path)
                s.path = path
            except OSError:
                pass  # the medium is failing: the kept part stays under its hidden name, which the message gives
        return s

    def _stopped(self, e: OSError, path: str | None = None) -> BaseException:
        """Salvage what was written, and the error that says what was kept and what to do."""
        if is_broken_pipe(e):
            return e
        if self._to_stdout():
            return io_fault(e, "-")
        what, todo = describe(e, path or (self.parts[-1] if self.parts and self.w is not None else self.output))
        todo = todo[0].upper() + todo[1:]
        part = self._salvage(what)
        kept = [k for k in self.closed + ([part.kept] if part is not None else []) if _frames(k)]
        received = sum(m.frames for m in self.report.modules.values())
        if not kept and (part is None or part.known):
            return CaptureFaultError(f"capture stopped: {what}; not one frame could be written, so no file was "
                                     f"left. {todo}")
        frames = sum(_frames(k) for k in kept)
        per_segment: dict[str, int] = {}
        for k in kept:
            for topic, n in k.topics.items():
                if topic.endswith("/imu") and topic.count("/") == 2:
                    per_segment[topic.split("/")[1]] = per_segment.get(topic.split("/")[1], 0) + n
        what_kept = (f"{frames} of {received} frames received ({', '.join(f'{s} {n}' for s, n in per_segment.items())}; "
                     f"{_time_range(min(k.start_ns for k in kept), max(k.end_ns for k in kept))})")
        n_files = len(self.closed) + (part is not None)
        last = part.path if part is not None else self.parts[len(self.closed) - 1]
        where = last if n_files == 1 else f"{n_files} parts, {self.parts[0]} to {last}"
        if part is None:  # the fault came as a new part began: the parts before it are complete
            return CaptureFaultError(f"capture stopped: {what}. Kept {what_kept} in {where}, each complete. {todo}")
        recover = f"armtrack recover {part.path} -o FIXED.mcap"
        if not part.known:
            return CaptureFaultError(f"capture stopped: {what}. What reached the medium is in {where} (at most "
                                     f"{what_kept}): once the medium is back, '{recover}' completes the last file "
                                     f"and says what it holds")
        closed = "closed as a valid MCAP file" if n_files == 1 else "the last one closed as a valid MCAP file"
        if not part.indexed:
            closed += f" without its index, for lack of room ('{recover}' adds one)"
        if not part.valid:
            closed = (f"{'' if n_files == 1 else 'the last one '}cut after its last whole chunk, with no room for its "
                      f"index: '{recover}' completes it")
        return CaptureFaultError(f"capture stopped: {what}. Kept {what_kept} in {where}, {closed}. {todo}")


def _frames(written: Written) -> int:
    """Frames in a written part: one /<segment>/imu message each."""
    return sum(n for topic, n in written.topics.items() if topic.endswith("/imu") and topic.count("/") == 2)


def _time_range(t0: int, t1: int) -> str:
    """Stamps as clock times when they are (a live capture's host clock), else seconds of the replay."""
    if t0 > 10**18:  # after 2001: Unix time
        clock = [time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t // 10**9)) + f".{t % 10**9 // 10**8}"
                 for t in (t0, t1)]
        return f"{clock[0]} to {clock[1][11:]} UTC, {(t1 - t0) / 1e9:.1f} s"
    return f"t = {t0 / 1e9:.2f} to {t1 / 1e9:.2f} s"


def capture_file(source, output, wire: WireProfile | None = None, start_ns: int = 0,
                 arguments: dict | None = None, protocol: str = "armtrack", split_bytes: int | None = None,
                 split_s: float | None = None, segment: str | None = None,
                 rate_hz: float | None = None, live=None) -> CaptureReport:
    """Replay recorded bytes (a file, or '-' for stdin) into ``output`` (parts with a split).

    segment: the one sensor the bytes are from (a WitMotion or x-IMU3 recording; armtrack's frames
    name their modules); rate_hz: the output rate a WitMotion's stamps follow; ``live``: handed
    each parsed batch (:class:`armtrack.pipeline.live.capture.LiveCapture`).
    """
    wire = wire or WireProfile.from_device("paper")
    if str(source) != "-" and os.path.isdir(str(source)):
        raise ArmtrackError(f"{source} is a folder; --from-file takes a file of recorded bytes")
    wire, (module,) = port_wire([PortSpec(str(source), segment)], wire)
    parser = make_parser(protocol, wire, module, rate_hz)
    report = CaptureReport(protocol=canonical(protocol), rejected=parser.rejected)
    if str(source) == "-":
        f, close = sys.stdin.buffer, False
    else:
        try:
            f, close = open(source, "rb"), True
        except FileNotFoundError:
            raise ArmtrackError(f"{source} does not exist") from None
        except OSError as e:
            raise io_fault(e, source, writing=False) from None
    # a replay's parts appear under their names when complete; after a failure, with what they hold
    cw = CaptureWriter(output, wire, report, start_ns, split_bytes, split_s, atomic=str(output) != "-")
    try:
        _replay(f, str(source), protocol, parser, report, cw, arguments, live)
    except CaptureFaultError:
        raise  # what was kept is kept, and said
    except BaseException:
        cw.close_after_failure()
        raise
    finally:
        if close:
            f.close()
    return report


def _replay(f, name: str, protocol: str, parser, report: CaptureReport, cw: CaptureWriter, arguments,
            live=None) -> None:
    """Read, parse and add in chunks (memory stays bounded), flushing every few megabytes."""
    since_flush = 0
    head = bytearray()  # the first bytes: which protocol they are, if none decodes
    # with a split, parts are cut at flushes: flush every small read, so a part ends close to its limit
    size = 4096 if (cw.split_bytes or cw.split_s) else 16 * READ_SIZE
    while True:
        try:
            chunk = f.read(size)
        except OSError as e:
            raise io_fault(e, name, writing=False) from None
        if not chunk:
            break
        report.bytes_read += len(chunk)
        if len(head) < SNIFF_BYTES:
            head += chunk[:SNIFF_BYTES - len(head)]
        samples = parser.feed(chunk)
        if len(samples):
            cw.add(samples)
            if live is not None:
                live.offer(samples)
        since_flush += len(chunk)
        if since_flush >= 64 * READ_SIZE or cw.split_bytes or cw.split_s:  # parts are cut at flushes
            cw.flush(sync=False)
            since_flush = 0
    last = parser.finish()
    if len(last):
        cw.add(last)
        if live is not None:
            live.offer(last)
    report.count_rejected([parser])
    report.skipped_bytes += parser.pending  # a frame cut off at the end of the recording
    if not any(m.frames or m.field_samples for m in report.modules.values()) and not report.unknown_modules:
        raise nothing_decoded(name, protocol, bytes(head), cw.wire, report.bytes_read, report.rejected,
                              report.crc_errors)
    cw.finish(arguments)


class _LiveRecording:
    """The samples of every port of a live capture on their way to the one writer: each module's
    device clock mapped to the host's as samples arrive, and what waits for the next flush."""

    def __init__(self, output, wire: WireProfile, report: CaptureReport, split_bytes, split_s, live=None):
        self.output, self.wire, self.report, self.split = output, wire, report, (split_bytes, split_s)
        self.live = live  # the live view, handed each batch as it arrives (it never makes this wait)
        self.cw: CaptureWriter | None = None  # made when the first sample arrives (its time starts the file)
        self.pending: list[Samples] = []
        self.host_clocks = {mid: HostClock() for mid in wire.modules}
        self.device_clock = {mid: WrappingCounter(1 << 32) for mid in wire.modules}  # the device times the clocks see
        self.imu_samples = 0

    def arrived(self, samples: Samples) -> None:
        """Samples just read from a port (a live view would take them from here)."""
        arrived = time.time_ns()
        present = set(samples.module.tolist())  # a read holds a few samples: no np.unique, no mask for one module
        for mid in present:
            if mid in self.host_clocks:
                t_us = samples.t_us if len(present) == 1 else samples.t_us[samples.module == mid]
                self.host_clocks[mid].observe(self.device_clock[mid].unwrap(t_us)[-1] / 1e6, arrived)
        if self.cw is None:
            self.cw = CaptureWriter(self.output, self.wire, self.report, arrived, *self.split,
                                    host_clocks=self.host_clocks)
        self.pending.append(samples)
        self.imu_samples += samples.imu_count
        if self.live is not None:
            self.live.offer(samples, arrived)

    def flush(self) -> None:
        """What arrived, into the file and onto the disk."""
        if self.cw is not None and self.pending:
            self.cw.add(Samples.concatenate(self.pending))
            self.pending = []
            self.cw.flush()

    def note(self, text: str, t_ns: int) -> None:
        if self.cw is not None:
            self.cw._note(t_ns, text)

    def finish(self, arguments) -> None:
        try:
            if self.pending:
                self.cw.add(Samples.concatenate(self.pending))
            self.cw.finish(arguments)
        except CaptureFaultError:
            raise
        except BaseException:
            self.cw.close_after_failure()
            raise


def _reopen(readers: list[PortReader], rec: _LiveRecording, now: float, t_start: float) -> None:
    """--reconnect: try the ports whose device went away, every 0.2 s; log the ones that came back."""
    for r in readers:
        if r.dev is None and now - r.tried_at >= 0.2:
            gone_at = r.gone_at
            try:
                r.open()
            except ArmtrackError:
                r.tried_at = now
                continue
            rec.note(f"{r.spec.name}: the device went away ({r.gone_why}) and came back after {now - gone_at:.1f} s",
                     rec.cw.start_ns + int((now - t_start) * 1e9) if rec.cw is not None else 0)


def capture_port(port, output, wire: WireProfile | None = None, *, baud: int = 921600,
                 duration_s: float | None = None, max_frames: int | None = None, flush_interval_s: float = 2.0,
                 reconnect: bool = False, arguments: dict | None = None, status=None,
                 protocol: str = "armtrack", split_bytes: int | None = None, split_s: float | None = None,
                 configure: bool = False, rate_hz: float | None = None, say=None, live=None) -> CaptureReport:
    """Read serial ports until ``duration_s``, ``max_frames``, Ctrl-C or SIGTERM, writing ``output`` as it goes.

    port: a device path, or a list of :class:`PortSpec` (``SEGMENT=DEV``: one sensor per port, all
    in one recording). Each port has its reader and its protocol's parser; one writer takes the
    samples of all. Every ``flush_interval_s`` the samples received are written to the file as
    chunks and synced to disk, so a crash loses at most that much (``armtrack recover`` rewrites the
    file's summary). A device that goes away ends the capture with everything received written and
    an error that says so, or, with ``reconnect``, capture waits for it to come back (the other
    ports go on) and goes on in the same file. Bytes that arrive for ``MISMATCH_S`` without one
    sample decoding are an error naming the likely cause (baud, protocol). ``configure``: first set
    the device's rate (``rate_hz``) and outputs, and say what was set (``say(text)``).
    ``status(text)`` is called about once a second (the command's live status line). ``live`` is
    handed each parsed batch as it arrives (:class:`armtrack.pipeline.live.capture.LiveCapture`).
    """
    import select
    import signal

    specs = [PortSpec(port)] if isinstance(port, str) else list(port)
    wire, modules = port_wire(specs, wire or WireProfile.from_device("paper"))
    readers = [PortReader(s, baud, protocol, wire, mid, rate_hz) for s, mid in zip(specs, modules)]
    parsers = [r.parser for r in readers]
    report = CaptureReport(protocol=canonical(protocol), rejected=parsers[0].rejected)
    sent = configure_bytes(protocol, rate_hz) if configure else None  # a bad rate is an error before any port opens
    try:
        for r in readers:
            r.open()
    except ArmtrackError:
        for r in readers:
            r.close()
        raise
    stop = {"why": None}

    def on_signal(signum, frame):
        # a flag, not an exception: a batch of samples is never cut off half-added (and added twice)
        stop["why"] = "Ctrl-C" if signum == signal.SIGINT else "SIGTERM"

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    rec = _LiveRecording(output, wire, report, split_bytes, split_s, live)
    t_start = time.monotonic()
    last_flush = last_status = t_start
    failure: ArmtrackError | None = None  # what ends the capture as an error, once the file is written
    gone: list[PortReader] = []  # the ports whose device went away (without --reconnect)
    try:
        if sent is not None:
            for r in readers:
                r.write(sent[0])
                (say or report.configured.append)(f"configured {r.spec.name}: " + "; ".join(sent[1]))
        last_read = 0.0
        while stop["why"] is None and failure is None:
            # the bytes of a short wait come in one read
            time.sleep(max(0.0, last_read + (READ_PERIOD_S if live is None else LIVE_READ_PERIOD_S) - time.monotonic()))
            last_read = time.monotonic()
            _reopen(readers, rec, time.monotonic(), t_start)
            opened = [r for r in readers if r.dev is not None]
            ready = select.select(opened, [], [], 0.05)[0] if opened else time.sleep(0.05) or []
            now = time.monotonic()
            for r in ready:
                try:
                    samples = r.read(now)
                except PortGone as e:
                    r.gone(str(e), now)
                    if not reconnect:
                        report.unplugged = str(e) if len(readers) == 1 else f"{r.spec.name}: {e}"
                        gone.append(r)
                        stop["why"] = "unplugged"
                    continue
                if len(samples):
                    rec.arrived(samples)
            failure = next((f for f in (r.mismatch(now) for r in readers) if f is not None), None)
            if now - last_flush >= flush_interval_s:
                rec.flush()
                last_flush = now
            if status is not None and now - last_status >= 1.0:
                status(f"{rec.imu_samples} {report.unit}, {sum(p.crc_errors for p in parsers)} {report.rejected}, "
                       f"{sum(p.resyncs for p in parsers)} resyncs, {now - t_start:.0f} s")
                last_status = now
            if (duration_s is not None and now - t_start >= duration_s) or (
                    max_frames is not None and rec.imu_samples >= max_frames):
                break
    except CaptureFaultError:
        raise  # the writer kept what it had, and says so
    except BaseException:
        if rec.cw is not None:
            rec.cw.close_after_failure()
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for r in readers:
            r.close()
    for p in parsers:  # the samples the end of the stream completes
        last = p.finish()
        if len(last):
            rec.arrived(last)
    report.count_rejected(parsers)
    report.bytes_read = sum(r.bytes_read for r in readers)
    if sent is not None and canonical(protocol) == "ximu3":
        report.configured.extend(f"{r.spec.name}: {acknowledged(r.parser.commands, sent[0])}" for r in readers)
    where = ", ".join(r.spec.path for r in readers)
    if rec.cw is None:
        if failure is not None:
            raise failure
        if report.unplugged:
            raise ArmtrackError(f"{where} went away before any frame arrived ({report.unplugged}): is the device "
                                f"plugged in and sending?")
        raise ArmtrackError(f"no valid frame was received from {where} ({report.bytes_read} bytes read, "
                            f"{report.crc_errors} {report.rejected}): check --baud, --protocol and the device profile")
    rec.finish(arguments)
    kept = f"everything received until then ({rec.imu_samples} {report.unit}) is in {output}"
    if failure is not None:
        raise CaptureEndedError(f"{failure}. The capture stopped; {kept}", report)
    if report.unplugged:
        raise CaptureEndedError(f"the device on {gone[0].spec.name} went away during the capture ({gone[0].gone_why}); "
                                f"{kept}. With --reconnect capture waits for it to come back", report)
    return report
