"""A capture's samples as a source's steps: ``/<segment>/imu`` and ``/<segment>/mag`` pieces, SI.

The live view sees the samples as the capture's parsers yield them (every protocol's
:class:`~armtrack.formats.wire.samples.Samples`), before the capture's writer
has stamped them (it does at each flush, seconds later), and must not touch the writer's state:
:class:`FrameSteps` keeps its own. The stamps are made as the capture makes them: the device's
microsecond clock unwrapped per module, then ``start_ns`` + device time (recorded bytes) or the
device time on the host's clock (a live port: :class:`~armtrack.device.host_clock.HostClock`,
its own, fed the same arrivals), so a live message's log time is its frame's host stamp. A
frame whose stamp does not come after its module's last (a repeat, a clock that went back) is
left out of the view; the recording keeps it, as it does.
"""

from __future__ import annotations

import numpy as np

from armtrack.device.host_clock import HostClock
from armtrack.device.wire_profile import WireProfile
from armtrack.formats.mcap.chunk_stream import Step
from armtrack.formats.mcap.topic_data import TopicData
from armtrack.formats.wire.samples import Samples
from armtrack.pipeline.capture.run import WrappingCounter


class SampleSteps:
    """Samples to Steps for the modules of ``wire``; ``start_ns``: the stamps of recorded bytes
    (start + device time), or None for a live port (host clocks)."""

    def __init__(self, wire: WireProfile, start_ns: int | None):
        self.wire = wire
        self.start_ns = start_ns
        self.modules = sorted(wire.modules.items())
        self.clock = {mid: WrappingCounter(1 << 32) for mid in wire.modules}
        self.host = None if start_ns is not None else {mid: HostClock() for mid in wire.modules}
        self.last = {mid: -1 for mid in wire.modules}
        # the topics' names, made once: a step comes at every push of the view
        self._topics = {mid: self.topics(seg) for mid, seg in self.modules}

    def topics(self, seg: str) -> tuple[str, str]:
        return f"/{seg}/imu", f"/{seg}/mag"

    def step(self, samples: Samples, arrived_ns: int) -> Step:
        """The pieces of a parsed batch (that arrived by ``arrived_ns``, host clock), and how far
        each module's topics are known. A batch holds a few samples: each column is indexed
        once per module, only where it is read."""
        pieces = {}
        present = set(samples.module.tolist())
        for mid, seg in self.modules:
            if mid not in present:
                continue
            at = np.flatnonzero(samples.module == mid) if len(present) > 1 else None
            t_us = self.clock[mid].unwrap(samples.t_us if at is None else samples.t_us[at])
            if self.host is not None:
                self.host[mid].observe(t_us[-1] / 1e6, arrived_ns)
                t_ns = self.host[mid].map(t_us / 1e6)
            else:
                t_ns = self.start_ns + t_us * 1000
            if t_ns[0] <= self.last[mid] or not (t_ns[1:] > t_ns[:-1]).all():
                keep = t_ns > np.maximum.accumulate(np.concatenate(([self.last[mid]], t_ns[:-1])))
                if not keep.any():
                    continue
                at, t_ns = (np.flatnonzero(keep) if at is None else at[keep]), t_ns[keep]
            self.last[mid] = int(t_ns[-1])
            imu, field = self._topics[mid]
            gyro, acc, is_imu, fresh = samples.gyro, samples.acc, samples.imu, samples.mag_fresh
            if at is not None:
                gyro, acc, is_imu, fresh = gyro[at], acc[at], is_imu[at], fresh[at]
            t = t_ns
            if not is_imu.all():
                t, gyro, acc = t_ns[is_imu], gyro[is_imu], acc[is_imu]
            if len(t):
                pieces[imu] = TopicData(imu, "sensor_msgs/msg/Imu", t, {"t": t, "angular_velocity": gyro,
                                                                        "linear_acceleration": acc},
                                        {"frame_id": seg})
            if fresh.any():
                rows = np.flatnonzero(fresh) if at is None else at[fresh]
                t = t_ns[fresh]
                pieces[field] = TopicData(field, "sensor_msgs/msg/MagneticField", t,
                                          {"t": t, "magnetic_field": samples.mag[rows]}, {"frame_id": seg})
        known = {topic: self.last[mid] for mid, _ in self.modules for topic in self._topics[mid]}
        return Step(pieces, known)
