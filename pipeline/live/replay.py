"""``armtrack replay FILE --live``: a recording served as a live capture would be, at its own pace.

The file is read as fuse reads it (:mod:`armtrack.pipeline.engine.source`: an indexed file's
chunks in time order, else the recording whole), its sensor topics cut into blocks of
:data:`BLOCK_S` of log time, each sent when its time comes (``speed`` times the recorded pace),
through the same live arm as ``capture --live`` (:class:`~armtrack.pipeline.live.arm.LiveArm`).
Each segment's field is used or left out as ``fuse`` decides it (the recording's field is judged
over the whole file first: :mod:`armtrack.pipeline.fuse.magnetometer`), and the filters are
fuse's with ``--compensation off``: the live orientations are those ``armtrack fuse FILE
--compensation off`` writes. ``loop`` starts again at the end, with fresh filters.
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.errors import ArmtrackError
from armtrack.formats.mcap.topic_blocks import rows
from armtrack.pipeline.engine.source import run_streamed
from armtrack.pipeline.fuse import magnetometer
from armtrack.pipeline.fuse.bank import read_fields, segment_feed
from armtrack.pipeline.fuse.run import _sensor_topic, fuse_job, recorded_gyro_sampling
from armtrack.pipeline.live.arm import OTHERS_INTERVAL_S, LiveArm
from armtrack.pipeline.live.server import DEFAULT_HOST, DEFAULT_PORT, LiveServer
from armtrack.pipeline.live.view import LiveView

#: s of log time per block sent
BLOCK_S = 0.02


@dataclass
class ReplayReport:
    passes: int = 0  # times the recording was played through
    duration_s: float = 0.0  # of one pass, log time
    published: int = 0  # messages sent (on the topics someone watched)
    stopped: str | None = None  # Ctrl-C or SIGTERM
    shown: str = ""  # the view's summary

    def to_text(self) -> str:
        text = (f"replayed {self.passes} time{'s' if self.passes != 1 else ''} ({self.duration_s:.1f} s of recording "
                f"each), {self.published} messages sent to the topics watched; {self.shown}")
        return text + (f"; stopped by {self.stopped}" if self.stopped else "")


def replay_live(source, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, speed: float = 1.0,
                loop: bool = False, say=None) -> ReplayReport:
    """Serve ``source`` live (see the module docstring) until its end (or, with ``loop``, Ctrl-C)."""
    if not np.isfinite(speed) or speed <= 0:
        raise ArmtrackError(f"--speed must be a positive factor (1 the recorded pace), not {speed}")
    report = ReplayReport()
    stop = threading.Event()
    previous = _on_signals(stop, report)
    try:
        server = LiveServer(host, port, say=say)
        try:
            run_streamed(lambda src: _replay(src, server, speed, loop, stop, report), source, _sensor_topic)
        finally:
            server.stop()
            report.published = server.published
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return report


def _on_signals(stop: threading.Event, report: ReplayReport) -> dict:
    if threading.current_thread() is not threading.main_thread():
        return {}

    def on_signal(signum, frame):
        report.stopped = "Ctrl-C" if signum == signal.SIGINT else "SIGTERM"
        stop.set()

    return {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}


def _replay(src, server: LiveServer, speed: float, loop: bool, stop: threading.Event, report: ReplayReport) -> None:
    rec = src.rec
    segments = sorted(rec.segments)
    if not segments:
        raise ArmtrackError(f"{rec.source} has no sensor topics (/<segment>/imu) to replay")
    probe = {seg: segment_feed(src, seg, None) for seg in segments}
    fields = read_fields(src, probe)
    left_out = {seg for seg, (tm, values) in fields.items()
                if not magnetometer.decide(seg, "auto", tm, values, probe[seg].corrected).used}
    arm_json = rec.attachment("arm.json")
    geometry = ArmGeometry.from_json(arm_json.data.decode()) if arm_json is not None else None
    job = fuse_job(geometry, recorded_gyro_sampling(rec), "off")

    def feeds():
        made = {seg: segment_feed(src, seg, None) for seg in segments}
        for seg in left_out:
            made[seg].leave_out_field()
        return made

    while not stop.is_set():
        arm = LiveArm(server, feeds(), job, geometry or ArmGeometry())
        if not report.passes:
            server.announce()
        view = LiveView(lambda step: arm.push(*step), wait=True, idle=arm.flush, idle_s=OTHERS_INTERVAL_S)
        try:
            report.duration_s = _play(src, arm, view, speed, stop)
        finally:
            view.close()
        report.shown = view.summary()
        if view.failure is not None:
            raise view.failure
        report.passes += 1
        if not loop:
            break


def _play(src, arm: LiveArm, view: LiveView, speed: float, stop: threading.Event) -> float:
    """One pass: the sensor topics' steps cut into blocks, each offered when its log time comes;
    the log time played (s)."""
    topics = sorted({t for feed in arm.feeds.values() for t in feed.topics.values() if t is not None})
    fields = {}
    for feed in arm.feeds.values():
        for topic, names in feed.fields().items():
            fields.setdefault(topic, set()).update(names)
    start_wall = start_log = last = None
    for step in src.steps(topics, fields):
        for pieces, known, end in _blocks(step, int(BLOCK_S * 1e9)):
            if stop.is_set():
                return 0.0 if start_log is None else (last - start_log) / 1e9
            if start_log is None:
                start_wall, start_log = time.monotonic(), min(int(p.log_time[0]) for p in pieces.values())
            wait = start_wall + (end - start_log) / 1e9 / speed - time.monotonic()
            if wait > 0:
                stop.wait(wait)
            view.offer((pieces, known))
            last = end
    return 0.0 if start_log is None else (last - start_log) / 1e9


def _blocks(step, block_ns: int):
    """A step's pieces cut at every ``block_ns`` of log time: (pieces, known, the block's last log
    time) per block, ``known`` (per topic) no further than the block reaches."""
    present = {topic: p for topic, p in step.pieces.items() if len(p)}
    if not present:
        return
    first = min(int(p.log_time[0]) for p in present.values())
    last = max(int(p.log_time[-1]) for p in present.values())
    edges = np.arange(first + block_ns, last + block_ns, block_ns, dtype=np.int64)
    # a piece out of log-time order (rare: a writer's last flush) goes whole, with the last block
    cuts = {topic: np.searchsorted(p.log_time, edges) if (np.diff(p.log_time) >= 0).all()
            else np.r_[np.zeros(len(edges) - 1, np.int64), len(p)] for topic, p in present.items()}
    begin = dict.fromkeys(present, 0)
    for i, edge in enumerate(edges):
        final = i == len(edges) - 1
        pieces = {}
        for topic, p in present.items():
            end = len(p) if final else int(cuts[topic][i])
            if end > begin[topic]:
                pieces[topic] = rows(p, slice(begin[topic], end))
                begin[topic] = end
        known = dict(step.known) if final else {t: min(int(k), int(edge) - 1) for t, k in step.known.items()}
        if pieces:
            yield pieces, known, (last if final else int(edge) - 1)
