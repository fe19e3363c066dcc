"""``capture --live``: the frames the capture parses, shown live while it records.

:class:`LiveCapture` is what the capture's loop hands each parsed batch to
(:meth:`LiveCapture.offer`, which never waits: :class:`~armtrack.pipeline.live.view.LiveView`).
On the live side's thread the frames become steps (:class:`~armtrack.pipeline.live.frames.FrameSteps`)
and go through the live arm (:class:`~armtrack.pipeline.live.arm.LiveArm`). The field is left
out (6-axis): what capture receives is the raw field, and a heading from an uncalibrated field
would mislead (``fuse`` leaves out a field that looks uncalibrated); the arm is the default one
(``kinematics`` without arm.json).
"""

from __future__ import annotations

from armtrack.arm import ArmGeometry
from armtrack.device.wire_profile import WireProfile
from armtrack.pipeline.fuse.feed import SegmentFeed
from armtrack.pipeline.fuse.run import fuse_job, stage_gyro_sampling
from armtrack.pipeline.live.arm import LiveArm
from armtrack.pipeline.live.frames import FrameSteps
from armtrack.pipeline.live.server import DEFAULT_HOST, DEFAULT_PORT, LiveServer
from armtrack.pipeline.live.view import LiveView


class LiveCapture:
    """The live view of a capture with ``wire`` (device profile ``profile``), served on
    ``host``:``port``; ``start_ns``: the stamps of recorded bytes (None: a live port)."""

    def __init__(self, wire: WireProfile, profile: str, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 start_ns: int | None = None, say=None):
        self.server = LiveServer(host, port, say=say)
        self.steps = FrameSteps(wire, start_ns)
        feeds = {seg: SegmentFeed(seg, f"/{seg}/imu", None, None, None, None) for seg in wire.modules.values()}
        job = fuse_job(None, stage_gyro_sampling("capture", {"profile": profile}), "off")
        self.arm = LiveArm(self.server, feeds, job, ArmGeometry())
        self.server.announce()
        self.view = LiveView(self._show)

    def offer(self, frames, arrived_ns: int = 0) -> None:
        """A parsed batch, that arrived by ``arrived_ns`` (host clock; a live port's)."""
        self.view.offer((frames, arrived_ns))

    def _show(self, item) -> None:
        step = self.steps.step(*item)
        self.arm.push(step.pieces, step.known)

    def close(self) -> str:
        """Stop serving; what the view showed and dropped."""
        self.view.close()
        self.server.stop()
        return self.view.summary()
