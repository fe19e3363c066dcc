"""``armtrack emulate``: a recording streamed as device frames, with faults on request.

The two modules' IMU samples are merged in time order; each frame carries the module's latest
magnetometer sample (flag bit 0 when it is a new one), a sequence number and the device time in
microseconds since the first sample. Faults, all seeded: junk bytes between frames, a bit flipped
in some frames, frames dropped, and a disconnect after some seconds. What was sent and broken is
returned (and printed by the command).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.device.wire_profile import WireProfile
from armtrack.formats.io_faults import io_fault, is_broken_pipe
from armtrack.formats.output import atomic_output
from armtrack.pipeline.engine.stage_io import read_input
from armtrack.formats.wire.binary import FLAG_MAG_FRESH, FRAME_SIZE, encode_frames
from armtrack.formats.wire.csv_lines import encode_lines


@dataclass(frozen=True)
class Faults:
    """junk_rate: junk bursts per frame (each 1-40 random bytes); bit_flip_rate, drop_rate: the
    fraction of frames with one bit flipped, or not sent; disconnect_s: stop after this many
    seconds of device time (None: never); seed: for all of them."""

    junk_rate: float = 0.0
    bit_flip_rate: float = 0.0
    drop_rate: float = 0.0
    disconnect_s: float | None = None
    seed: int = 0


@dataclass
class EmulateReport:
    frames: dict[str, int] = field(default_factory=dict)
    dropped: int = 0
    corrupted: int = 0
    junk_bytes: int = 0
    bytes_sent: int = 0
    disconnected_at_s: float | None = None

    def to_text(self) -> str:
        sent = ", ".join(f"{seg} {n}" for seg, n in self.frames.items())
        text = (f"sent {sum(self.frames.values())} frames ({sent}), {self.bytes_sent} bytes; broke: {self.corrupted} "
                f"frames with a flipped bit, {self.dropped} dropped, {self.junk_bytes} junk bytes")
        if self.disconnected_at_s is not None:
            text += f"; disconnected at {self.disconnected_at_s:.2f} s"
        return text


def frame_fields(source, wire: WireProfile):
    """The frames' fields of a recording, in send order: module (n,), sequence (n,), t_us (n,),
    fresh-field flags (n,), counts (n, 9), device time (n,) s."""
    rec = read_input(source, lambda t: t.count("/") == 2 and t.split("/")[2] in ("imu", "mag")
                     and not t.startswith("/truth/"), required=False)
    parts = []
    for mid, seg in sorted(wire.modules.items()):
        if f"/{seg}/imu" not in rec.topics:
            continue
        imu = rec.topic(f"/{seg}/imu")
        n = len(imu.t)
        mag = np.zeros((n, 3))
        fresh = np.zeros(n, bool)
        if f"/{seg}/mag" in rec.topics and len(rec.topic(f"/{seg}/mag")):
            m = rec.topic(f"/{seg}/mag")
            latest = np.searchsorted(m.t, imu.t, side="right") - 1  # the latest field sample by then
            ok = latest >= 0
            mag[ok] = m["magnetic_field"][latest[ok]]
            fresh[1:] = latest[1:] != latest[:-1]
            fresh[0] = ok[0]
            fresh &= ok
        counts = wire.to_counts(imu["angular_velocity"], imu["linear_acceleration"], mag)
        parts.append((np.full(n, mid, np.uint8), imu.t, fresh, counts))
    if not parts:
        raise ArmtrackError(f"{rec.source} has no /<segment>/imu for the modules {wire.modules}")
    module = np.concatenate([p[0] for p in parts])
    t_ns = np.concatenate([p[1] for p in parts])
    fresh = np.concatenate([p[2] for p in parts])
    counts = np.concatenate([p[3] for p in parts])
    seq = np.concatenate([np.arange(len(p[0])) % 65536 for p in parts])
    order = np.argsort(t_ns, kind="stable")
    module, t_ns, fresh, counts, seq = module[order], t_ns[order], fresh[order], counts[order], seq[order]
    t_dev = (t_ns - t_ns[0]) / 1e9
    t_us = (np.rint(t_dev * 1e6).astype(np.int64) % 2**32).astype(np.uint32)
    return module, seq.astype(np.uint16), t_us, np.where(fresh, FLAG_MAG_FRESH, 0).astype(np.uint8), counts, t_dev


def frame_stream(source, wire: WireProfile) -> tuple[bytes, np.ndarray, np.ndarray, np.ndarray]:
    """The clean binary frames of a recording: (bytes, module id (n,), device time s (n,), counts (n, 9))."""
    module, seq, t_us, flags, counts, t_dev = frame_fields(source, wire)
    return encode_frames(module, seq, t_us, flags, counts), module, t_dev, counts


def emulate(source, output, wire: WireProfile | None = None, faults: Faults | None = None,
            speed: float | None = None, protocol: str = "binary") -> EmulateReport:
    """Stream ``source`` as frames to ``output`` (a path, '-' or a pty/serial device path).

    speed: None as fast as possible; 1.0 real time, 2.0 twice as fast (paced in 10 ms steps).
    protocol: ``binary`` or ``csv`` (docs/wire.md; CSV has no CRC, so a flipped bit there can
    go unnoticed).
    """
    wire = wire or WireProfile.from_device("paper")
    faults = faults or Faults()
    if protocol == "csv":
        return _emulate_csv(source, output, wire, faults, speed)
    if protocol != "binary":
        raise ArmtrackError(f"unknown protocol {protocol!r}; protocols: binary, csv")
    data, module, t_dev, _ = frame_stream(source, wire)
    rng = np.random.default_rng(faults.seed)
    n = len(module)
    frames = np.frombuffer(data, np.uint8).reshape(n, FRAME_SIZE).copy()
    keep = rng.random(n) >= faults.drop_rate
    report = EmulateReport()
    if faults.disconnect_s is not None:
        before = t_dev < faults.disconnect_s
        keep &= before
        report.disconnected_at_s = float(faults.disconnect_s)
    flip = (rng.random(n) < faults.bit_flip_rate) & keep
    rows = np.flatnonzero(flip)
    # a flipped bit anywhere after the sync bytes: the CRC must catch it
    byte = rng.integers(2, FRAME_SIZE, len(rows))
    frames[rows, byte] ^= (1 << rng.integers(0, 8, len(rows))).astype(np.uint8)
    report.corrupted = len(rows)
    report.dropped = int((~keep).sum()) - (0 if faults.disconnect_s is None else int((~before).sum()))
    junk_after = (rng.random(n) < faults.junk_rate) & keep
    for mid, seg in wire.modules.items():
        if (module == mid).any():
            report.frames[seg] = int((keep & ~flip & (module == mid)).sum())
    kept = np.flatnonzero(keep)
    # Lay the kept frames out with their junk bursts after them: the buffer starts as junk (no
    # byte of it is the sync byte 0xA5, so junk cannot hide a frame's start) and the frames are
    # written over it at their offsets.
    junk_len = np.where(junk_after[kept], rng.integers(1, 41, len(kept)), 0)
    ends = np.cumsum(FRAME_SIZE + junk_len)
    starts = ends - FRAME_SIZE - junk_len
    buf = rng.integers(0, 255, int(ends[-1]) if len(kept) else 0).astype(np.uint8)
    buf[buf == 0xA5] = 0x00
    if len(kept):
        buf[starts[:, None] + np.arange(FRAME_SIZE)] = frames[kept]
    report.junk_bytes = int(junk_len.sum())
    payload = buf.tobytes()
    report.bytes_sent = len(payload)
    if speed is None:
        _write(output, payload)
        return report
    _paced(output, payload, starts + FRAME_SIZE, t_dev[kept], speed)
    return report


def _emulate_csv(source, output, wire: WireProfile, faults: Faults, speed: float | None) -> EmulateReport:
    """The CSV protocol: lines dropped, junk lines between them, a disconnect; bit flips in a line."""
    module, seq, t_us, _, counts, t_dev = frame_fields(source, wire)
    rng = np.random.default_rng(faults.seed)
    n = len(module)
    keep = rng.random(n) >= faults.drop_rate
    report = EmulateReport()
    before = np.ones(n, bool) if faults.disconnect_s is None else t_dev < faults.disconnect_s
    report.dropped = int((~keep & before).sum())
    keep &= before
    if faults.disconnect_s is not None:
        report.disconnected_at_s = float(faults.disconnect_s)
    kept = np.flatnonzero(keep)
    lines = encode_lines(module[kept], seq[kept], t_us[kept], counts[kept]).split(b"\n")[:-1]
    flip = rng.random(len(kept)) < faults.bit_flip_rate
    junk = rng.random(len(kept)) < faults.junk_rate
    report.corrupted = int(flip.sum())
    for i in np.flatnonzero(flip | junk):  # only the faulty lines, a small fraction, are touched one by one
        line = bytearray(lines[i])
        if flip[i]:
            pos = rng.integers(0, len(line))
            line[pos] ^= 1 << int(rng.integers(0, 8))
            line = line.replace(b"\n", b"?")
        lines[i] = bytes(line)
        if junk[i]:
            garbage = rng.integers(32, 127, rng.integers(1, 41)).astype(np.uint8).tobytes()
            lines[i] += b"\n" + garbage
            report.junk_bytes += len(garbage) + 1
    for mid, seg in wire.modules.items():
        if (module == mid).any():
            report.frames[seg] = int(((module[kept] == mid) & ~flip).sum())
    payload = b"\n".join(lines) + b"\n"
    report.bytes_sent = len(payload)
    if speed is None:
        _write(output, payload)
        return report
    ends = np.cumsum([len(x) + 1 for x in lines])
    _paced(output, payload, ends, t_dev[kept], speed)
    return report


def _is_device(path) -> bool:
    return isinstance(path, str) and path.startswith("/dev/")


def _write(output, payload: bytes) -> None:
    """All of it at once: a file atomically, a device (a pty, a serial port) as it is."""
    if not _is_device(output):
        with atomic_output(output) as f:
            f.write(payload)
        return
    try:
        with open(output, "wb", buffering=0) as f:
            f.write(payload)
    except OSError as e:
        raise io_fault(e, output) from None


def _paced(output, payload: bytes, frame_ends: np.ndarray, t_dev: np.ndarray, speed: float) -> None:
    """Write ``payload`` in step with the device time, in 10 ms steps (each frame by its time)."""
    if speed <= 0:
        raise ArmtrackError("--speed must be positive")
    try:
        _write_paced(output, payload, frame_ends, t_dev / speed)
    except OSError as e:
        if is_broken_pipe(e):
            raise
        raise io_fault(e, output) from None


def _write_paced(output, payload: bytes, frame_ends: np.ndarray, times: np.ndarray) -> None:
    start = time.monotonic()
    with open(output, "wb", buffering=0) if output != "-" else os.fdopen(os.dup(1), "wb", buffering=0) as f:
        written = 0
        for step in np.arange(0.0, times[-1] + 0.01, 0.01) if len(times) else ():
            due = np.searchsorted(times, step, side="right")
            upto = int(frame_ends[due - 1]) if due else 0
            if upto > written:
                f.write(payload[written:upto])
                written = upto
            delay = start + step + 0.01 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        f.write(payload[written:])
