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
from armtrack.pipeline.capture.run import _Counter as WrappingCounter


class SampleSteps:
    """Samples to Steps for the modules of ``wire``; ``start_ns``: the stamps of recorded bytes
    (start + device time), or None for a live port (host clocks)."""

    def __init__(self, wire: WireProfile, start_ns: int | None):
        self.wire = wire
        self.start_ns = start_ns
        self.clock = {mid: WrappingCounter(1 << 32) for mid in wire.modules}
        self.host = None if start_ns is not None else {mid: HostClock() for mid in wire.modules}
        self.last = {mid: -1 for mid in wire.modules}

    def topics(self, seg: str) -> tuple[str, str]:
        return f"/{seg}/imu", f"/{seg}/mag"

    def step(self, samples: Samples, arrived_ns: int) -> Step:
        """The pieces of a parsed batch (that arrived by ``arrived_ns``, host clock), and how far
        each module's topics are known."""
        pieces = {}
        for mid, seg in sorted(self.wire.modules.items()):
            sel = samples.module == mid
            if not sel.any():
                continue
            t_us = self.clock[mid].unwrap(samples.t_us[sel])
            if self.host is not None:
                self.host[mid].observe(t_us[-1] / 1e6, arrived_ns)
                t_ns = self.host[mid].map(t_us / 1e6)
            else:
                t_ns = self.start_ns + t_us * 1000
            keep = t_ns > np.maximum.accumulate(np.r_[self.last[mid], t_ns[:-1]])
            if not keep.any():
                continue
            rows = samples.select(np.flatnonzero(sel)[keep])
            t_ns = t_ns[keep]
            self.last[mid] = int(t_ns[-1])
            imu, field = self.topics(seg)
            if rows.imu.any():
                pieces[imu] = TopicData(imu, "sensor_msgs/msg/Imu", t_ns[rows.imu],
                                        {"t": t_ns[rows.imu], "angular_velocity": rows.gyro[rows.imu],
                                         "linear_acceleration": rows.acc[rows.imu]}, {"frame_id": seg})
            if rows.mag_fresh.any():
                fresh = rows.mag_fresh
                pieces[field] = TopicData(field, "sensor_msgs/msg/MagneticField", t_ns[fresh],
                                          {"t": t_ns[fresh], "magnetic_field": rows.mag[fresh]}, {"frame_id": seg})
        known = {topic: self.last[mid] for mid, seg in self.wire.modules.items() for topic in self.topics(seg)}
        return Step(pieces, known)
