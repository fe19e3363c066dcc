"""One segment, and both arm segments with lever-arm compensation, fused in blocks (the forward filter).

:class:`SegmentStream` compensates a segment's own lever arm (eq. 11; w' waits half a
derivative window), filters (:class:`~armtrack.fusion.stream.ForwardFilter`) and removes the
elbow's term with the fused attitude (eq. 15). :class:`ArmStream` runs the upper arm ahead, and
passes each forearm sample on once the upper arm's estimates cover its time: the upper arm's
attitude and rates at the forearm's times, their derivative, the elbow's acceleration
(eqs. 13-14). Both give, to the bit, what :func:`armtrack.fusion.arm.fuse_segment` and
:func:`armtrack.fusion.arm.fuse_arm` give at once: those are one push and a finish.

A push takes :class:`~armtrack.fusion.rows.Rows` of the samples: ``t`` (s), ``gyro``, ``acc``,
``mag`` (field at the IMU's times, or None), ``acc_ok``, ``mag_ok``, ``gyro_saturated``; it
returns a :class:`StreamOutput` of the samples done, in order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.fusion.derivative import DerivativeStream
from armtrack.fusion.lever_arm import DERIVATIVE_POLYORDER, DERIVATIVE_WINDOW_S, compensate, elbow_acceleration_world
from armtrack.fusion.result import FusionResult, concatenate_results
from armtrack.fusion.rows import Rows
from armtrack.fusion.settings import FusionSettings
from armtrack.fusion.stream import ForwardFilter
from armtrack.quaternion import matrix_from_quaternion, quaternion_conjugate, quaternion_normalize, quaternion_rotate

INPUTS = ("t", "gyro", "acc", "mag", "acc_ok", "mag_ok", "gyro_saturated")


@dataclass
class StreamOutput:
    """The samples a push finished: their inputs (``rows``), the filter's result, |a| - g of the
    specific force as given (m/s^2), and the specific force after compensation (n, 3)."""

    rows: Rows
    result: FusionResult
    epsilon_raw: np.ndarray
    compensated: np.ndarray

    def __len__(self) -> int:
        return len(self.result)

    @staticmethod
    def join(parts: list["StreamOutput"]) -> "StreamOutput":
        parts = [p for p in parts if p is not None]
        rows = parts[0].rows
        for p in parts[1:]:
            rows = rows.join(p.rows)
        return StreamOutput(rows, concatenate_results([p.result for p in parts]),
                            np.concatenate([p.epsilon_raw for p in parts]),
                            np.concatenate([p.compensated for p in parts]))


def epsilon_of(acc: np.ndarray, gravity: float) -> np.ndarray:
    """|a| - g (n,), m/s^2, of specific forces acc (n, 3): np.linalg.norm's sums to the bit
    ((x^2 + y^2) + z^2), four times faster than its reduction over the rows' three columns."""
    s = acc * acc
    return np.sqrt(s[:, 0] + s[:, 1] + s[:, 2]) - gravity


def samples(t, gyro, acc, mag=None, acc_ok=None, mag_ok=None, gyro_saturated=None, elbow=None) -> Rows:
    """The Rows a push takes (None where a stream does without)."""
    n = len(t)
    return Rows(t=np.asarray(t, float), gyro=np.asarray(gyro, float), acc=np.asarray(acc, float),
                mag=None if mag is None else np.asarray(mag, float),
                acc_ok=np.ones(n, bool) if acc_ok is None else np.asarray(acc_ok, bool),
                mag_ok=np.ones(n, bool) if mag_ok is None else np.asarray(mag_ok, bool),
                gyro_saturated=np.zeros((n, 3), bool) if gyro_saturated is None else np.asarray(gyro_saturated, bool),
                elbow=None if elbow is None else np.asarray(elbow, float))


class SegmentStream:
    """One segment's forward fusion in blocks.

    r: the sensor's position in its own frame, m (its own lever arm, eq. 11), or None;
    has_mag: field samples come with every push; has_elbow: every push's rows hold ``elbow``,
    the world-frame acceleration to remove (eq. 15).
    """

    def __init__(self, settings: FusionSettings, *, r=None, has_mag: bool, has_elbow: bool = False):
        self.settings = settings
        self.r = None if r is None else np.asarray(r, float)
        self.derivative = DerivativeStream(DERIVATIVE_WINDOW_S, DERIVATIVE_POLYORDER) if r is not None else None
        self.filter = ForwardFilter(settings, has_mag=has_mag, acc_world_offset=has_elbow)
        self.before: Rows | None = None  # waiting for their angular acceleration
        self.inside: Rows | None = None  # in the filter, not yet out

    def empty(self) -> StreamOutput:
        """An output of no samples."""
        return self._filter(None, final=False)

    def push(self, rows: Rows) -> StreamOutput:
        ready = rows
        if self.derivative is not None:
            w_dot = self.derivative.push(rows["t"], rows["gyro"])
            ready = self._with_derivative(rows, w_dot)
        return self._filter(ready, final=False)

    def finish(self) -> StreamOutput:
        ready = None
        if self.derivative is not None:
            ready = self._with_derivative(None, self.derivative.finish())
        return self._filter(ready, final=True)

    def _with_derivative(self, rows: Rows | None, w_dot: np.ndarray) -> Rows:
        waiting = rows if self.before is None else self.before.join(rows)
        k = len(w_dot)
        ready, self.before = waiting.take(0, k), waiting.take(k)
        return ready.with_columns(acc=compensate(ready["acc"], ready["gyro"], w_dot, self.r), raw_acc=ready["acc"])

    def _filter(self, ready: Rows | None, final: bool) -> StreamOutput:
        parts = []
        if ready is not None and len(ready):
            if "raw_acc" not in ready.columns:
                ready = ready.with_columns(raw_acc=ready["acc"])
            parts.append(self.filter.push(ready["t"], ready["gyro"], ready["acc"], ready["mag"],
                                          acc_world_offset=ready.columns.get("elbow"), acc_ok=ready["acc_ok"],
                                          mag_ok=ready["mag_ok"], gyro_saturated=ready["gyro_saturated"]))
            self.inside = ready if self.inside is None else self.inside.join(ready)
        if final:
            parts.append(self.filter.finish())
        result = concatenate_results(parts)
        n = len(result)
        if self.inside is None:
            done = Rows(t=np.zeros(0), gyro=np.zeros((0, 3)), acc=np.zeros((0, 3)), raw_acc=np.zeros((0, 3)))
        else:
            done, self.inside = self.inside.take(0, n), self.inside.take(n)
        acc = done["acc"]
        elbow = done.columns.get("elbow")
        if elbow is not None:  # the elbow's term, rotated with the fused attitude (eq. 15)
            acc = acc - quaternion_rotate(quaternion_conjugate(result.q), elbow)
        raw = done["raw_acc"]
        return StreamOutput(done.with_columns(acc=raw), result, epsilon_of(raw, self.settings.gravity), acc)


def shares_heading(upper_mag: bool, forearm_mag: bool) -> bool:
    """Whether the forearm can be compensated: the elbow's term (eq. 15) turns the upper arm's
    world into the forearm's, R2^T R1, which needs both headings in one world: the field's, seen
    by both. A segment fused without its field keeps the heading it started with, each its own
    (measured, the modern profile's session fused 6-axis: the forearm compensated with the elbow's
    term rotated so erred by 141 deg of heading and 3.1 deg of inclination, against 32 and 1.1
    deg as the baseline)."""
    return upper_mag and forearm_mag


def sensor_lever_arms(geometry: ArmGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The lever arms in the sensors' own frames, m: the upper-arm sensor's from the shoulder, the
    forearm sensor's from the elbow, and the elbow from the shoulder in the upper-arm sensor's
    frame (r_S = M^T r_seg, M = R_seg<-S: the mounts)."""
    m_u = matrix_from_quaternion(np.asarray(geometry.upper_mount, float))
    m_f = matrix_from_quaternion(np.asarray(geometry.forearm_mount, float))
    return (m_u.T @ np.asarray(geometry.upper_sensor, float), m_f.T @ np.asarray(geometry.forearm_sensor, float),
            m_u.T @ np.array([0.0, geometry.upper_arm_length, 0.0]))


class ElbowFeed:
    """The forearm's inputs with the elbow's acceleration (eqs. 13-14), from the upper arm's
    estimates as they come, in order: each forearm sample is passed on once the upper arm's
    estimates cover its time, with the upper arm's attitude and bias-free rates interpolated at
    it, and once their derivative's window has come.

    r_elbow: the elbow in the upper-arm sensor's frame, m.
    """

    def __init__(self, r_elbow: np.ndarray):
        self.r_elbow = r_elbow
        self.w1_dot = DerivativeStream(DERIVATIVE_WINDOW_S, DERIVATIVE_POLYORDER)
        # the upper arm's estimates at its own times, kept from the one at or before the first
        # forearm sample still waiting: its attitude (sign-continuous) and bias-free rates
        self.t_u = np.zeros(0)
        self.q_u = np.zeros((0, 4))
        self.w_u = np.zeros((0, 3))
        self.last_q: np.ndarray | None = None  # the last upper attitude as the filter gave it
        self.flipped = False  # whether that one's sign is flipped in q_u
        self.waiting: Rows | None = None  # forearm samples beyond the upper arm's estimates
        self.deriving: Rows | None = None  # forearm samples waiting for w1's derivative
        self.upper_done = False  # the upper arm's estimates are all in: they cover every forearm sample

    def push(self, up: StreamOutput | None, forearm: Rows | None) -> Rows | None:
        """The upper arm's next output (or None) and the forearm's next samples (or None): the
        forearm's inputs now complete (``INPUTS`` and ``elbow``, m/s^2 in the world), or None."""
        self._keep_upper(up)
        if forearm is not None and len(forearm):
            self.waiting = forearm if self.waiting is None else self.waiting.join(forearm)
        if self.waiting is None or not len(self.t_u):
            return None
        covered = len(self.waiting) if self.upper_done else int(np.searchsorted(self.waiting["t"], self.t_u[-1],
                                                                                side="right"))
        return self._take(covered, final=False)

    def upper_finished(self, up: StreamOutput | None) -> None:
        """The upper arm's last output: from now on each forearm sample pushed is covered (the
        estimates hold their last value beyond the upper arm's end, as np.interp does)."""
        self._keep_upper(up)
        self.upper_done = True

    def finish(self, up: StreamOutput | None, forearm: Rows | None = None) -> Rows | None:
        """The upper arm's last output and the forearm's last samples: the rest of the forearm's inputs."""
        self._keep_upper(up)
        if forearm is not None and len(forearm):
            self.waiting = forearm if self.waiting is None else self.waiting.join(forearm)
        return self._take(0 if self.waiting is None else len(self.waiting), final=True)

    def _keep_upper(self, up: StreamOutput | None) -> None:
        if up is None or not len(up):
            return
        q = up.result.q
        # sign continuity across blocks, as quaternion_continuous over the whole recording
        prev = self.last_q[None, :] if self.last_q is not None else q[:1]
        neg = np.einsum("ij,ij->i", q, np.concatenate([prev, q[:-1]])) < 0
        if self.last_q is None:
            neg[0] = False
        flip = (np.cumsum(neg) + self.flipped) % 2 == 1
        qc = np.where(flip[:, None], -q, q)
        self.last_q, self.flipped = q[-1].copy(), bool(flip[-1])
        self.t_u = np.concatenate([self.t_u, up.rows["t"]])
        self.q_u = np.concatenate([self.q_u, qc])
        self.w_u = np.concatenate([self.w_u, up.rows["gyro"] - up.result.bias])

    def _take(self, covered: int, final: bool) -> Rows | None:
        parts = []
        if covered:
            rows, self.waiting = self.waiting.take(0, covered), self.waiting.take(covered)
            t = rows["t"]
            q1 = quaternion_normalize(np.stack([np.interp(t, self.t_u, self.q_u[:, i]) for i in range(4)], axis=1))
            w1 = np.stack([np.interp(t, self.t_u, self.w_u[:, i]) for i in range(3)], axis=1)
            parts.append(self._elbow(rows.with_columns(q1=q1, w1=w1), self.w1_dot.push(t, w1)))
            if len(self.waiting):  # keep the upper arm's estimates from the one before the next forearm sample
                j = max(0, int(np.searchsorted(self.t_u, self.waiting["t"][0], side="right")) - 1)
                self.t_u, self.q_u, self.w_u = self.t_u[j:], self.q_u[j:], self.w_u[j:]
        if final:
            parts.append(self._elbow(None, self.w1_dot.finish()))
        return Rows.joined(parts)

    def _elbow(self, rows: Rows | None, w1_dot: np.ndarray) -> Rows | None:
        waiting = rows if self.deriving is None else self.deriving.join(rows)
        if waiting is None:
            return None
        k = len(w1_dot)
        ready, self.deriving = waiting.take(0, k), waiting.take(k)
        if not k:
            return None
        elbow = elbow_acceleration_world(ready["q1"], ready["w1"], w1_dot, self.r_elbow)
        return Rows(**{name: ready[name] for name in INPUTS}, elbow=elbow)


class ArmStream:
    """Upper arm, then forearm compensated with the upper arm's estimates, in blocks. Without a
    field on both segments (:func:`shares_heading`) the forearm is fused as the baseline
    (:meth:`FusionSettings.uncompensated`), its output in place of the compensated one."""

    def __init__(self, geometry: ArmGeometry, settings: FusionSettings, *, upper_mag: bool, forearm_mag: bool):
        r_upper, r_forearm, r_elbow = sensor_lever_arms(geometry)
        self.upper = SegmentStream(settings, r=r_upper, has_mag=upper_mag)
        self.elbow = shares_heading(upper_mag, forearm_mag)
        if self.elbow:
            self.forearm = SegmentStream(settings, r=r_forearm, has_mag=forearm_mag, has_elbow=True)
        else:
            self.forearm = SegmentStream(settings.uncompensated(), has_mag=forearm_mag)
        self.feed = ElbowFeed(r_elbow)

    def push(self, upper: Rows, forearm: Rows) -> tuple[StreamOutput, StreamOutput]:
        up = self.push_upper(upper)
        return up, self.push_forearm(up, forearm)

    def finish(self) -> tuple[StreamOutput, StreamOutput]:
        up = self.finish_upper()
        return up, self.finish_forearm(up)

    # The two halves touch separate state: the forearm's half of one block may run on another
    # thread while the upper arm's half of the next block runs (each half in order).

    def push_upper(self, upper: Rows) -> StreamOutput:
        """The upper arm's samples: the upper arm's output, for :meth:`push_forearm`."""
        return self.upper.push(upper)

    def finish_upper(self) -> StreamOutput:
        return self.upper.finish()

    def push_forearm(self, up: StreamOutput | None, forearm: Rows | None) -> StreamOutput:
        """The forearm's samples (or None), after the upper arm's output ``up`` of the same push."""
        if not self.elbow:
            return self.forearm.push(forearm) if forearm is not None else self.forearm.empty()
        ready = self.feed.push(up, forearm)
        return self.forearm.push(ready) if ready is not None else self.forearm.empty()

    def finish_forearm(self, up: StreamOutput) -> StreamOutput:
        """The forearm's last samples, after the upper arm's last output ``up``."""
        if not self.elbow:
            return self.forearm.finish()
        ready = self.feed.finish(up)
        parts = [self.forearm.push(ready)] if ready is not None else []
        parts = [p for p in parts + [self.forearm.finish()] if len(p)]
        return StreamOutput.join(parts) if parts else self.forearm.empty()
