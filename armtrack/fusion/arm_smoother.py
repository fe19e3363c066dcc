"""One segment, and both arm segments with lever-arm compensation, smoothed in blocks.

The offline twins of :mod:`armtrack.fusion.arm_stream`, with a
:class:`~armtrack.fusion.smoother_stream.BlockSmoother` where those have a forward filter.
:class:`SmoothedSegmentStream` compensates a segment's own lever arm as its samples come
(eq. 11), keeps them in the store, and at :meth:`~SmoothedSegmentStream.finish` gives back its
smoothed output a block at a time, the elbow's term removed with the smoothed attitude
(eq. 15). :class:`SmoothedArmStream` smooths the upper arm, then feeds the forearm the smoothed
upper arm's blocks in forward order (attitude and bias-free rates at the forearm's times, their
derivative, the elbow's acceleration: :class:`~armtrack.fusion.arm_stream.ElbowFeed`), the
forearm's own samples read back from the store, and smooths the forearm. Both give, to the bit,
what :func:`armtrack.fusion.arm.fuse_segment` and :func:`armtrack.fusion.arm.fuse_arm` give with
``smoother=True``: those are one push and a finish, the blocks in memory.

A push takes the :class:`~armtrack.fusion.rows.Rows` that :mod:`.arm_stream`'s pushes take and
returns nothing; the output comes at the finish, as
:class:`~armtrack.fusion.arm_stream.StreamOutput` blocks whose ``rows`` hold ``t`` (s),
``gyro`` and ``acc`` (the specific force as given).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.fusion.arm_stream import INPUTS, ElbowFeed, StreamOutput, epsilon_of, sensor_lever_arms, shares_heading
from armtrack.fusion.block_store import BlockStore
from armtrack.fusion.derivative import DerivativeStream
from armtrack.fusion.lever_arm import DERIVATIVE_POLYORDER, DERIVATIVE_WINDOW_S, compensate
from armtrack.fusion.rows import Rows
from armtrack.fusion.settings import FusionSettings
from armtrack.fusion.smoother_stream import BLOCK_SAMPLES, VECTOR_BYTES, BlockSmoother, bytes_per_sample
from armtrack.fusion.smoother_stream import input_bytes, output_bytes
from armtrack.quaternion import quaternion_conjugate, quaternion_rotate

#: bytes per sample of the forearm's samples kept until the smoothed upper arm comes: t, gyro,
#: acc, mag, acc_ok, mag_ok, the three saturation flags
FOREARM_ROW_BYTES = 8 + 24 + 24 + 24 + 1 + 1 + 3


class SmoothedSegmentStream:
    """One segment's smoothed fusion in blocks.

    r: the sensor's position in its own frame, m (its own lever arm, eq. 11), or None;
    has_mag: field samples come with every push; has_elbow: every push's rows hold ``elbow``,
    the world-frame acceleration to remove (eq. 15); store, key, block_samples: as
    :class:`~armtrack.fusion.smoother_stream.BlockSmoother` takes them.
    """

    def __init__(self, settings: FusionSettings, *, store: BlockStore, r=None, has_mag: bool, has_elbow: bool = False,
                 key: str = "segment", block_samples: int = BLOCK_SAMPLES):
        self.settings = settings
        self.r = None if r is None else np.asarray(r, float)
        self.derivative = DerivativeStream(DERIVATIVE_WINDOW_S, DERIVATIVE_POLYORDER) if r is not None else None
        self.smoother = BlockSmoother(settings, has_mag=has_mag, store=store, acc_world_offset=has_elbow, key=key,
                                      keep=("raw_acc",) if r is not None else (), block_samples=block_samples)
        self.before: Rows | None = None  # waiting for their angular acceleration

    @staticmethod
    def bytes_per_sample(has_mag: bool, lever_arm: bool = False, has_elbow: bool = False, now: str = "most") -> int:
        """What the store holds per sample of the segment, bytes: at ``most``, or while the
        samples come (``inputs``), or while the output is read (``output``)."""
        kind = {"most": bytes_per_sample, "inputs": input_bytes, "output": output_bytes}[now]
        return kind(has_mag, has_elbow, VECTOR_BYTES if lever_arm else 0)

    def push(self, rows: Rows) -> None:
        if self.derivative is None:
            self._smooth(rows)
            return
        w_dot = self.derivative.push(rows["t"], rows["gyro"])
        self._smooth(self._with_derivative(rows, w_dot))

    def finish(self) -> Iterator[StreamOutput]:
        """The output of every sample, in order, a block at a time."""
        if self.derivative is not None:
            self._smooth(self._with_derivative(None, self.derivative.finish()))
        names = ("t", "gyro", "acc") + (("offset",) if self.smoother.has_offset else ()) + self.smoother.keep
        return self._outputs(self.smoother.finish(names))

    def _with_derivative(self, rows: Rows | None, w_dot: np.ndarray) -> Rows:
        waiting = rows if self.before is None else self.before.join(rows)
        k = len(w_dot)
        ready, self.before = waiting.take(0, k), waiting.take(k)
        return ready.with_columns(acc=compensate(ready["acc"], ready["gyro"], w_dot, self.r), raw_acc=ready["acc"])

    def _smooth(self, ready: Rows | None) -> None:
        if ready is None or not len(ready):
            return
        kept = {"raw_acc": ready["raw_acc"]} if self.derivative is not None else {}
        self.smoother.push(ready["t"], ready["gyro"], ready["acc"], ready["mag"],
                           acc_world_offset=ready.columns.get("elbow"), acc_ok=ready["acc_ok"], mag_ok=ready["mag_ok"],
                           gyro_saturated=ready["gyro_saturated"], **kept)

    def _outputs(self, blocks) -> Iterator[StreamOutput]:
        for rows, result in blocks:
            acc = rows["acc"]
            if self.smoother.has_offset:  # the elbow's term, rotated with the smoothed attitude (eq. 15)
                acc = acc - quaternion_rotate(quaternion_conjugate(result.q), rows["offset"])
            raw = rows["raw_acc"] if self.derivative is not None else rows["acc"]
            yield StreamOutput(Rows(t=rows["t"], gyro=rows["gyro"], acc=raw), result,
                               epsilon_of(raw, self.settings.gravity), acc)


class SmoothedArmStream:
    """Upper arm, then forearm compensated with the smoothed upper arm's estimates, smoothed in
    blocks. Without a field on both segments (:func:`~armtrack.fusion.arm_stream.shares_heading`)
    the forearm is smoothed as the baseline (:meth:`FusionSettings.uncompensated`), as
    :class:`~armtrack.fusion.arm_stream.ArmStream` fuses it.

    store, key, block_samples: as :class:`~armtrack.fusion.smoother_stream.BlockSmoother` takes
    them (the two segments' streams under ``key``).
    """

    def __init__(self, geometry: ArmGeometry, settings: FusionSettings, *, upper_mag: bool, forearm_mag: bool,
                 store: BlockStore, key: str = "arm", block_samples: int = BLOCK_SAMPLES):
        r_upper, r_forearm, r_elbow = sensor_lever_arms(geometry)
        self.store = store
        self.key = key
        self.block_samples = block_samples
        self.upper = SmoothedSegmentStream(settings, store=store, r=r_upper, has_mag=upper_mag, key=f"{key}/upper_arm",
                                           block_samples=block_samples)
        self.elbow = shares_heading(upper_mag, forearm_mag)
        if self.elbow:
            self.forearm = SmoothedSegmentStream(settings, store=store, r=r_forearm, has_mag=forearm_mag,
                                                 has_elbow=True, key=f"{key}/forearm", block_samples=block_samples)
        else:
            self.forearm = SmoothedSegmentStream(settings.uncompensated(), store=store, has_mag=forearm_mag,
                                                 key=f"{key}/forearm", block_samples=block_samples)
        self.feed = ElbowFeed(r_elbow)
        self.held: Rows | None = None  # forearm samples not yet in the store (less than a block)

    @staticmethod
    def bytes_per_sample(upper_mag: bool, forearm_mag: bool) -> int:
        """What the store holds at most per sample of each segment (the two at one rate), bytes:
        the upper arm's passes beside the forearm's samples; or, while the upper arm's output is
        read, the forearm's inputs coming in too; or the forearm's passes alone (the upper arm's
        streams gone once its output is read)."""
        elbow = shares_heading(upper_mag, forearm_mag)
        upper = {now: SmoothedSegmentStream.bytes_per_sample(upper_mag, True, now=now) for now in ("most", "output")}
        fore = {now: SmoothedSegmentStream.bytes_per_sample(forearm_mag, elbow, elbow, now=now)
                for now in ("most", "inputs")}
        if not elbow:  # the forearm's inputs wait beside the upper arm's passes
            return max(upper["most"] + fore["inputs"], fore["most"])
        return max(upper["most"] + FOREARM_ROW_BYTES, upper["output"] + FOREARM_ROW_BYTES + fore["inputs"], fore["most"])

    def push(self, upper: Rows | None, forearm: Rows | None) -> None:
        """The next samples of either segment or both (as their topics' chunks come)."""
        if upper is not None and len(upper):
            self.upper.push(upper)
        if forearm is None or not len(forearm):
            return
        if not self.elbow:
            self.forearm.push(forearm)
            return
        # the forearm waits for the smoothed upper arm: its samples go to the store as they come
        held = Rows(**{name: forearm[name] for name in INPUTS})
        self.held = held if self.held is None else self.held.join(held)
        whole = len(self.held) - len(self.held) % self.block_samples
        for a in range(0, whole, self.block_samples):
            self._hold(self.held.take(a, a + self.block_samples))
        self.held = self.held.take(whole)

    def finish(self) -> Iterator[tuple[str, StreamOutput]]:
        """Every sample's output, in order, a block at a time: ("upper_arm", output) blocks, then
        ("forearm", output) blocks. The forearm is smoothed as the upper arm's blocks are asked for."""
        if self.elbow and self.held is not None and len(self.held):
            self._hold(self.held)
            self.held = None
        return self._outputs()

    def _hold(self, rows: Rows) -> None:
        self.store.append(f"{self.key}/forearm/rows", {k: np.ascontiguousarray(v) for k, v in rows.columns.items()
                                                       if v is not None})

    def _held(self) -> Iterator[Rows]:
        for b in self.store.blocks(f"{self.key}/forearm/rows"):
            yield Rows(**b)

    def _outputs(self) -> Iterator[tuple[str, StreamOutput]]:
        if not self.elbow:
            for out in self.upper.finish():
                yield "upper_arm", out
            for out in self.forearm.finish():
                yield "forearm", out
            return
        held = self._held()
        read_to = -np.inf  # the time of the last forearm sample read back
        for up in self.upper.finish():
            yield "upper_arm", up
            # the forearm's samples up to the upper arm's last, and one block beyond
            rows = []
            while read_to <= up.rows["t"][-1]:
                block = next(held, None)
                if block is None:
                    read_to = np.inf
                    break
                rows.append(block)
                read_to = block["t"][-1]
            ready = self.feed.push(up, Rows.joined(rows))
            if ready is not None:
                self.forearm.push(ready)
        self.feed.upper_finished(None)
        for block in held:  # the forearm's samples after the upper arm's last
            ready = self.feed.push(None, block)
            if ready is not None:
                self.forearm.push(ready)
        ready = self.feed.finish(None)
        if ready is not None:
            self.forearm.push(ready)
        self.store.drop(f"{self.key}/forearm/rows")
        for out in self.forearm.finish():
            yield "forearm", out

