"""``capture --live``: the samples the capture parses, shown live while it records.

:class:`LiveCapture` is what the capture's loop hands each parsed batch to
(:meth:`LiveCapture.offer`, which never waits: :class:`~armtrack.pipeline.live.view.LiveView`).
On the live side's thread the samples become steps (:class:`~armtrack.pipeline.live.frames.SampleSteps`)
and go through the live arm (:class:`~armtrack.pipeline.live.arm.LiveArm`). The field is left
out (6-axis): what capture receives is the raw field, and a heading from an uncalibrated field
would mislead (``fuse`` leaves out a field that looks uncalibrated); the arm is the default one
(``kinematics`` without arm.json).
"""

from __future__ import annotations

import os

from armtrack.arm import ArmGeometry
from armtrack.errors import ArmtrackError
from armtrack.device.wire_profile import WireProfile
from armtrack.formats.wire.samples import Samples
from armtrack.pipeline.fuse.feed import SegmentFeed
from armtrack.pipeline.fuse.run import fuse_job, stage_gyro_sampling
from armtrack.pipeline.live.arm import OTHERS_INTERVAL_S, LiveArm, rehearse
from armtrack.pipeline.live.frames import SampleSteps
from armtrack.pipeline.live.server import DEFAULT_HOST, DEFAULT_PORT, LiveServer
from armtrack.pipeline.live.view import LiveView

#: s between the live arm's pushes at the least: a push's cost is mostly per push (about 1.5 ms
#: for two sensors: the filters' and the encoding's calls), not per sample. Shorter than the
#: capture's reads (:data:`armtrack.pipeline.capture.run.LIVE_READ_PERIOD_S`, 12 ms), so that each
#: read's samples are pushed as they come, not at the next push's turn
PUSH_INTERVAL_S = 0.01
#: the share of one core the live side's thread takes at most (pushes are spaced to keep it);
#: the environment's ARMTRACK_LIVE_CPU_SHARE sets another (docs/live.md). Pushed at every read,
#: two sensors at 200 Hz took about 14 % with reads every 10 ms, 13 % every 12 ms: at 15 % the
#: share spaced the pushes at every dearer one, and the latency's tail followed (bench_live on a
#: quiet machine, reads every 10 ms: p99 from the host stamp 20.5-21.5 ms at 15 %, 8.1-9.9 ms at 20 %)
CPU_SHARE = 0.2


def cpu_share() -> float:
    text = os.environ.get("ARMTRACK_LIVE_CPU_SHARE")
    if text is None:
        return CPU_SHARE
    try:
        share = float(text)
    except ValueError:
        share = float("nan")
    if not 0 < share <= 1:
        raise ArmtrackError(f"ARMTRACK_LIVE_CPU_SHARE must be a share of one core, 0 < share <= 1, not {text!r}")
    return share


class LiveCapture:
    """The live view of a capture with ``wire`` (device profile ``profile``), served on
    ``host``:``port``; ``start_ns``: the stamps of recorded bytes (None: a live port)."""

    def __init__(self, wire: WireProfile, profile: str, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 start_ns: int | None = None, say=None):
        share = cpu_share()
        self.server = LiveServer(host, port, say=say)
        self.steps = SampleSteps(wire, start_ns)
        job = fuse_job(None, stage_gyro_sampling("capture", {"profile": profile}), "off")

        def make_arm(out) -> LiveArm:
            feeds = {seg: SegmentFeed(seg, f"/{seg}/imu", None, None, None, None, rails=False) for seg in wire.modules.values()}
            # the field is forwarded, not fused
            field = {f"/{seg}/mag": "sensor_msgs/msg/MagneticField" for seg in wire.modules.values()}
            return LiveArm(out, feeds, job, ArmGeometry(), others=field)

        # the filters' compiled kernels load (holding the interpreter) before the port is read,
        # not on its first frames, whose arrival anchors the capture's host clock
        rehearse(make_arm)
        self.arm = make_arm(self.server)
        self.server.announce()
        self.view = LiveView(self._show, merge=_merged, interval_s=PUSH_INTERVAL_S, cpu_share=share,
                             idle=self.arm.flush, idle_s=OTHERS_INTERVAL_S)

    def offer(self, samples: Samples, arrived_ns: int = 0) -> None:
        """A parsed batch, that arrived by ``arrived_ns`` (host clock; a live port's)."""
        self.view.offer((samples, arrived_ns))

    def _show(self, item) -> None:
        step = self.steps.step(*item)
        self.arm.push(step.pieces, step.known)

    def close(self) -> str:
        """Stop serving; what the view showed and dropped."""
        self.view.close()
        self.server.stop()
        return self.view.summary()


def _merged(items: list) -> tuple:
    """Batches that waited, as one: their samples, and the last one's arrival."""
    return (items[0][0] if len(items) == 1 else Samples.concatenate([f for f, _ in items])), items[-1][1]
