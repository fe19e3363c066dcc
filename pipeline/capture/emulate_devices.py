"""``armtrack emulate --protocol witmotion|ximu3``: one segment of a recording as that device sends it.

WitMotion: per IMU sample one packet each of acceleration (0x51), angular rate (0x52), angles
(0x53, zero: the recording has no device estimate) and, once the field has a sample, magnetic
field (0x54, the latest field in counts of 1 mG, the unit WitMotion states for its Bluetooth
variant), temperature 25 degC. x-IMU3: inertial messages at the IMU stamps and magnetometer
messages at the field's (in a.u. of 50 uT), binary or ASCII, in time order. Faults, all seeded:
whole samples (WitMotion) or messages (x-IMU3) dropped, one bit flipped in a fraction of them,
junk after a fraction (WitMotion: 1-40 bytes, never the header byte; x-IMU3: a line of 1-40 bytes).
"""

from __future__ import annotations

import numpy as np

from armtrack.device import witmotion as wit
from armtrack.device import ximu3 as xi
from armtrack.device.wire_profile import WireProfile
from armtrack.errors import ArmtrackError
from armtrack.formats.wire.protocols import canonical
from armtrack.formats.wire.witmotion import encode_packets
from armtrack.formats.wire.ximu3 import encode_ascii, encode_binary
from armtrack.pipeline.capture.emulate import EmulateReport, Faults, _paced, _write, emulate
from armtrack.pipeline.engine.stage_io import read_input

#: the tesla of one emulated WitMotion magnetic count (1 mG) and of one x-IMU3 a.u. (about 50 uT)
WITMOTION_MAG_COUNT_T = 1e-7
XIMU3_AU_T = 50e-6
TEMPERATURE_COUNTS = 2500  # 25 degC


def emulate_protocol(source, output, wire: WireProfile | None = None, faults: Faults | None = None,
                     speed: float | None = None, protocol: str = "armtrack", segment: str | None = None,
                     ascii: bool = False) -> EmulateReport:
    """Stream ``source`` as ``protocol`` sends it (armtrack's frames and CSV: both modules; a device: one segment)."""
    name = canonical(protocol)
    wire = wire or WireProfile.from_device("paper")
    faults = faults or Faults()
    if name in ("armtrack", "csv"):
        if segment is not None:
            raise ArmtrackError("--segment picks the one sensor of a witmotion or ximu3 stream; armtrack's frames "
                                "carry every segment")
        return emulate(source, output, wire, faults, speed, "csv" if name == "csv" else "binary")
    seg, imu, mag = _segment(source, segment, wire)
    if name == "witmotion":
        chunks, times, intact, report = _witmotion(imu, mag, faults)
    else:
        chunks, times, intact, report = _ximu3(imu, mag, faults, ascii)
    report.frames[seg] = intact
    payload = b"".join(chunks)
    report.bytes_sent = len(payload)
    if speed is None:
        _write(output, payload)
    else:
        _paced(output, payload, np.cumsum([len(c) for c in chunks]), times, speed)
    return report


def _segment(source, segment: str | None, wire: WireProfile):
    """(segment, (t_ns, gyro, acc), (t_ns, field)) of one segment of the recording."""
    rec = read_input(source, lambda t: t.count("/") == 2 and t.split("/")[2] in ("imu", "mag")
                     and not t.startswith("/truth/"), required=False)
    names = [s for s in wire.modules.values() if f"/{s}/imu" in rec.topics]
    seg = segment if segment is not None else (names[0] if names else None)
    if seg is None or f"/{seg}/imu" not in rec.topics:
        have = sorted(t.split("/")[1] for t in rec.topics if t.endswith("/imu"))
        raise ArmtrackError(f"{rec.source} has no /{seg or '<segment>'}/imu to emulate (segments: "
                            f"{', '.join(have) or 'none'}); pick one with --segment")
    i = rec.topic(f"/{seg}/imu")
    imu = (i.t, i["angular_velocity"], i["linear_acceleration"])
    if f"/{seg}/mag" in rec.topics and len(rec.topic(f"/{seg}/mag")):
        m = rec.topic(f"/{seg}/mag")
        mag = (m.t, m["magnetic_field"])
    else:
        mag = (np.zeros(0, np.int64), np.zeros((0, 3)))
    return seg, imu, mag


def _counts(values, lsb):
    return np.clip(np.rint(values / lsb), -wit.FULL_SCALE, wit.FULL_SCALE - 1).astype(np.int16)


def _witmotion(imu, mag, faults: Faults):
    t, gyro, acc = imu
    n = len(t)
    rng = np.random.default_rng(faults.seed)
    latest = np.searchsorted(mag[0], t, side="right") - 1  # the latest field sample by then
    kinds = (wit.ACCELERATION, wit.ANGULAR_RATE, wit.ANGLES, wit.MAGNETIC)
    values = np.zeros((n, 4, 4), np.int16)
    values[:, 0, :3], values[:, 1, :3] = _counts(acc, wit.ACC_LSB), _counts(gyro, wit.GYRO_LSB)
    values[latest >= 0, 3, :3] = _counts(mag[1][latest[latest >= 0]], WITMOTION_MAG_COUNT_T)
    values[:, [0, 1, 3], 3] = TEMPERATURE_COUNTS
    packets = np.frombuffer(encode_packets(np.tile(kinds, n), values.reshape(-1, 4)), np.uint8)
    packets = packets.reshape(n, 4, wit.PACKET_SIZE).copy()
    sent = np.ones((n, 4), bool)
    sent[:, 3] = latest >= 0
    report = EmulateReport()
    keep = _until(t, faults, rng.random(n) >= faults.drop_rate, report)
    flip = (rng.random(n) < faults.bit_flip_rate) & keep
    which = rng.integers(0, 4, n)
    which = np.where(sent[np.arange(n), which], which, 0)  # a packet that is sent
    rows = np.flatnonzero(flip)
    byte, bit = rng.integers(0, wit.PACKET_SIZE, len(rows)), rng.integers(0, 8, len(rows))
    packets[rows, which[rows], byte] ^= (1 << bit).astype(np.uint8)
    report.corrupted = len(rows)
    junk = (rng.random(n) < faults.junk_rate) & keep
    chunks = []
    for i in np.flatnonzero(keep):  # one bytes object per sample: the pacing needs its end
        group = packets[i][sent[i]].tobytes()
        if junk[i]:
            garbage = rng.integers(0, 255, rng.integers(1, 41)).astype(np.uint8)
            garbage[garbage == wit.HEADER] = 0
            group += garbage.tobytes()
            report.junk_bytes += len(garbage)
        chunks.append(group)
    intact = int((keep & ~(flip & (which < 2))).sum())
    return chunks, (t[keep] - t[0]) / 1e9, intact, report


def _ximu3(imu, mag, faults: Faults, ascii: bool):
    t, gyro, acc = imu
    t0 = t[0] if not len(mag[0]) else min(t[0], mag[0][0])
    encode = encode_ascii if ascii else encode_binary
    inertial = encode("I", np.rint((t - t0) / 1e3), np.column_stack([gyro / xi.GYRO_UNIT, acc / xi.ACC_UNIT]))
    field = encode("M", np.rint((mag[0] - t0) / 1e3), mag[1] / XIMU3_AU_T)
    stamps = np.r_[t, mag[0]]
    is_imu = np.r_[np.ones(len(t), bool), np.zeros(len(mag[0]), bool)]
    order = np.lexsort((~is_imu, stamps))
    both = inertial + field
    messages = [both[i] for i in order]
    stamps, is_imu = stamps[order], is_imu[order]
    n = len(messages)
    rng = np.random.default_rng(faults.seed)
    report = EmulateReport()
    keep = _until(stamps, faults, rng.random(n) >= faults.drop_rate, report)
    flip = (rng.random(n) < faults.bit_flip_rate) & keep
    junk = (rng.random(n) < faults.junk_rate) & keep
    report.corrupted = int(flip.sum())
    for i in np.flatnonzero(flip | junk):  # only the faulty messages, a small fraction, one by one
        m = bytearray(messages[i])
        if flip[i]:
            pos = int(rng.integers(0, len(m)))
            m[pos] ^= 1 << int(rng.integers(0, 8))
        if junk[i]:
            garbage = rng.integers(0, 255, rng.integers(1, 41)).astype(np.uint8)
            garbage[garbage == xi.END] = 0
            m += garbage.tobytes() + b"\n"
            report.junk_bytes += len(garbage) + 1
        messages[i] = bytes(m)
    chunks = [messages[i] for i in np.flatnonzero(keep)]
    return chunks, (stamps[keep] - t0) / 1e9, int((keep & ~flip & is_imu).sum()), report


def _until(t_ns, faults: Faults, keep, report: EmulateReport):
    """The dropped ones counted, and the disconnect applied: what is sent."""
    before = np.ones(len(t_ns), bool) if faults.disconnect_s is None else (t_ns - t_ns[0]) / 1e9 < faults.disconnect_s
    report.dropped = int((~keep & before).sum())
    if faults.disconnect_s is not None:
        report.disconnected_at_s = float(faults.disconnect_s)
    return keep & before
