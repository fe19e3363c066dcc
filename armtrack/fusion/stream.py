"""The forward filter of one IMU, fed a recording in blocks: causal, in bounded memory.

:class:`ForwardFilter` takes the samples as they come (:meth:`~ForwardFilter.push`) and gives
back the estimates of those it could filter; :meth:`~ForwardFilter.finish` gives the rest. The
result is the same, to the bit, however the recording is cut into blocks:
:func:`armtrack.fusion.filter.estimate_orientation` is one push and a finish.

What it waits for before it filters a sample, and why:

- the start of each piece (the recording's first sample, and the first after a gap longer than
  ``reinit_gap_s``): ``max(init_window_s, REFERENCE_WINDOW_S)`` seconds and
  :data:`~armtrack.fusion.derivative.NOMINAL_INTERVALS` intervals of it, for the initial
  attitude, the reference field and the nominal sample interval;
- with a magnetometer, :data:`armtrack.fusion.magnetic.DELAY_AFTER` samples after it, which the
  magnetometer's delay estimate at it needs;
- two samples after a gap, which decide whether the gap starts a piece (a piece is at least two
  samples long).

Memory: the samples waiting (a few seconds at a piece's start, a few samples otherwise), the
kernel's state (:data:`armtrack.fusion.kernel.STATE_SIZE` values) and the delay estimate's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.fusion import magnetic
from armtrack.fusion.coefficients import NO_FIELD, coefficients
from armtrack.fusion.derivative import NOMINAL_INTERVALS, nominal_interval
from armtrack.fusion.kernel import FLAG_RESET, eskf_forward, initial_state
from armtrack.fusion.first_attitude import first_state
from armtrack.fusion.result import FusionResult, concatenate_results
from armtrack.fusion.settings import SAMPLING, FusionSettings

#: s of a piece's start from which the forward filter takes its reference field
REFERENCE_WINDOW_S = 2.0


@dataclass
class Samples:
    """A stream's samples, as the kernel takes them: in the forward filter, those pushed and not
    yet filtered (and the two before them, once a piece runs)."""

    t: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    mag: np.ndarray | None
    offset: np.ndarray | None  # acc_world_offset
    acc_ok: np.ndarray
    mag_ok: np.ndarray
    sat: np.ndarray

    NAMES = ("t", "gyro", "acc", "mag", "offset", "acc_ok", "mag_ok", "sat")

    def __len__(self) -> int:
        return len(self.t)

    # Written out rather than looped over NAMES: a live view takes and joins a few samples
    # at every push, where the loop's getattr calls cost more than the arrays' work.
    def take(self, a: int, b: int) -> "Samples":
        mag, offset = self.mag, self.offset
        return Samples(self.t[a:b], self.gyro[a:b], self.acc[a:b], None if mag is None else mag[a:b],
                       None if offset is None else offset[a:b], self.acc_ok[a:b], self.mag_ok[a:b], self.sat[a:b])

    def join(self, other: "Samples") -> "Samples":
        cat = np.concatenate
        mag, offset = self.mag, self.offset
        return Samples(cat((self.t, other.t)), cat((self.gyro, other.gyro)), cat((self.acc, other.acc)),
                       None if mag is None else cat((mag, other.mag)),
                       None if offset is None else cat((offset, other.offset)), cat((self.acc_ok, other.acc_ok)),
                       cat((self.mag_ok, other.mag_ok)), cat((self.sat, other.sat)))

    def copy(self) -> "Samples":
        mag, offset = self.mag, self.offset
        return Samples(self.t.copy(), self.gyro.copy(), self.acc.copy(), None if mag is None else mag.copy(),
                       None if offset is None else offset.copy(), self.acc_ok.copy(), self.mag_ok.copy(),
                       self.sat.copy())

    def columns(self) -> dict[str, np.ndarray]:
        """The arrays by name, without those not given (None)."""
        return {k: getattr(self, k) for k in self.NAMES if getattr(self, k) is not None}


@dataclass
class _Piece:
    """A piece being filtered: the kernel's state, its coefficients and delay estimate."""

    state: np.ndarray
    coefficients: object
    delays: magnetic.DelayTracker | None
    fixed_delay: float | None
    reset: bool  # the piece follows a gap: its first sample carries FLAG_RESET
    index: int = 0  # samples of the piece filtered so far
    tail: Samples | None = None  # the last filtered samples: the next step's increment and the delay's lags reach back


def checked_block(t_s, gyro, acc, mag, offset, acc_ok, mag_ok, sat, *, has_mag: bool, has_offset: bool,
                  last_t: float | None) -> Samples:
    """A block of samples as a stream takes them (the arguments of
    :meth:`ForwardFilter.push`), checked and in the kernel's dtypes; ``last_t``: the time of the
    sample before it (s), or None."""
    t = np.ascontiguousarray(t_s, float)
    n = len(t)
    gyro = np.ascontiguousarray(gyro, float)
    acc = np.ascontiguousarray(acc, float)
    if gyro.shape != (n, 3) or acc.shape != (n, 3):
        raise ArmtrackError("gyro and accelerometer must be (n, 3) each, with one row per sample time")
    if (mag is not None) != has_mag:
        raise ArmtrackError("give field samples with every block, or with none")
    if (offset is not None) != has_offset:
        raise ArmtrackError("give acc_world_offset with every block, or with none")
    if n and not (t[0] > (-np.inf if last_t is None else last_t) and (t[1:] > t[:-1]).all()):
        raise ArmtrackError("sample times must increase strictly (sort and de-duplicate them first)")
    return Samples(
        t, gyro, acc,
        None if mag is None else np.ascontiguousarray(mag, float),
        None if offset is None else np.ascontiguousarray(offset, float),
        np.ones(n, np.bool_) if acc_ok is None else np.ascontiguousarray(acc_ok, np.bool_),
        (np.ones(n, np.bool_) if mag_ok is None else np.ascontiguousarray(mag_ok, np.bool_)) & has_mag,
        np.zeros((n, 3), np.bool_) if sat is None else np.ascontiguousarray(sat, np.bool_),
    )


def piece_cut(before: float | None, t: np.ndarray, done: int, gap_s: float, final: bool) -> tuple[int | None, int | None]:
    """Where a gap longer than ``gap_s`` (s) cuts samples at times ``t`` (s) into a new piece:
    (its index in t, or None; the index of a gap not yet decided, or None). ``before``: the time
    of the sample before them in the running piece (None at its start), which holds ``done``
    samples. A piece is at least two samples long, and so is the one after it (which the samples
    to come decide, unless the recording has ended: ``final``)."""
    steps = (np.flatnonzero(t[1:] - t[:-1] > gap_s) + 1).tolist()
    if before is not None and t[0] - before > gap_s:
        steps.insert(0, 0)
    for c in steps:
        if done + c < 2:
            continue
        if len(t) - c >= 2:
            return c, None
        return None, (None if final else c)
    return None, None


#: filtered samples kept for the next block: the rotation increment needs 2, a delay point DELAY_BEFORE
TAIL = max(2, magnetic.DELAY_BEFORE)


class ForwardFilter:
    """The causal forward filter of one IMU (see the module docstring).

    settings: :class:`FusionSettings`; has_mag: whether field samples will be given (every push
    the same); acc_world_offset: whether each push gives a world-frame acceleration to remove
    (the elbow's); q0: the first piece's initial attitude (default: from its first samples).
    """

    def __init__(self, settings: FusionSettings, *, has_mag: bool, acc_world_offset: bool = False, q0=None):
        if settings.gyro_sampling not in SAMPLING:
            raise ArmtrackError(f"gyro_sampling must be one of {', '.join(SAMPLING)}, not {settings.gyro_sampling!r}")
        self.settings = settings
        self.has_mag = has_mag
        self.has_offset = acc_world_offset
        self.q0 = q0
        self.pending: Samples | None = None  # pushed, not yet filtered
        self.piece: _Piece | None = None
        self.pieces = 0
        self.last_t: float | None = None

    @property
    def waiting(self) -> int:
        """Samples pushed and not yet given back."""
        return 0 if self.pending is None else len(self.pending)

    # --- feeding ---------------------------------------------------------------------------

    def push(self, t_s, gyro, acc, mag=None, *, acc_world_offset=None, acc_ok=None, mag_ok=None,
             gyro_saturated=None, last: bool = False):
        """Add samples (as :func:`armtrack.fusion.filter.estimate_orientation` takes them);
        returns the FusionResult of the samples filtered now, the oldest of those not yet given back.
        ``last``: no samples follow these, so every one is filtered now (a push, then
        :meth:`finish`, in one run of the kernel)."""
        block = self._block(t_s, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_saturated)
        self.pending = block if self.pending is None or not len(self.pending) else self.pending.join(block)
        return self._run(final=last)

    def finish(self):
        """The FusionResult of every sample still waiting."""
        return self._run(final=True)

    def _block(self, t_s, gyro, acc, mag, offset, acc_ok, mag_ok, sat) -> Samples:
        block = checked_block(t_s, gyro, acc, mag, offset, acc_ok, mag_ok, sat, has_mag=self.has_mag,
                              has_offset=self.has_offset, last_t=self.last_t)
        if len(block):
            self.last_t = float(block.t[-1])
        return block

    # --- filtering -------------------------------------------------------------------------

    def _run(self, final: bool):
        out = []
        while self.pending is not None and len(self.pending):
            p = self.pending
            cut, undecided = self._cut(p, final)
            if self.piece is None:
                first_end = cut if cut is not None else len(p)
                if cut is None and not final and (undecided is not None or not self._start_ready(p)):
                    break
                self._start(p.take(0, first_end))
            if cut is not None:
                ready, piece_end = cut, True
            elif final:
                ready, piece_end = len(p), True
            else:
                # the field's delay estimate looks DELAY_AFTER samples ahead; without a field
                # nothing does, and a live view gets each sample as soon as it is decided
                ready = (len(p) if undecided is None else undecided) - (magnetic.DELAY_AFTER if self.has_mag else 0)
                piece_end = False
            if ready <= 0:
                if piece_end:  # a gap right after the last filtered sample: the next piece begins
                    self.piece = None
                    continue
                break
            out.append(self._filter(ready, piece_end))
        return concatenate_results(out)

    def _cut(self, p: Samples, final: bool) -> tuple[int | None, int | None]:
        before = self.piece.tail.t[-1] if self.piece is not None and self.piece.tail is not None else None
        return piece_cut(before, p.t, self.piece.index if self.piece is not None else 0, self.settings.reinit_gap_s,
                         final)

    def _start_ready(self, p: Samples) -> bool:
        """Enough of a piece's start for its initial attitude, reference field and nominal
        interval, and for the delays of the reference window's samples."""
        window = max(self.settings.init_window_s, REFERENCE_WINDOW_S)
        beyond = np.count_nonzero(p.t >= p.t[0] + window)
        return len(p) > NOMINAL_INTERVALS and beyond > magnetic.DELAY_AFTER

    def _start(self, first: Samples) -> None:
        """A new piece from its first samples: initial attitude, coefficients, delay tracker."""
        s = self.settings
        dt = nominal_interval(first.t)
        # the windows are the samples before a time: prefixes (the times increase), taken as slices
        mag = first.mag
        delays = fixed = None
        ref = NO_FIELD
        if mag is not None:
            near = int(np.searchsorted(first.t, first.t[0] + REFERENCE_WINDOW_S))
            if s.mag_delay_s is not None:
                fixed = float(s.mag_delay_s)
                d_near = np.full(near, fixed)
            else:
                delays = magnetic.DelayTracker(dt)
                # causal: the window's delays are those of a tracker that stops at its end
                d_near = magnetic.DelayTracker(dt).delays(first.gyro, mag, 0, 0, near, len(first))
            ref = magnetic.field_reference(*magnetic.field_of(
                magnetic.undelay(first.gyro[:near], mag[:near], d_near), first.acc[:near]))
        c = coefficients(s, ref, True, dt)
        q0, P0 = first_state(s, c, first.t, first.gyro, first.acc, mag, self.q0 if self.pieces == 0 else None)
        state = initial_state(q0, np.zeros(3), P0, first.gyro[0], first.acc[0], c)
        self.piece = _Piece(state, c, delays, fixed, reset=self.pieces > 0)
        self.pieces += 1

    def _filter(self, ready: int, piece_end: bool):
        """Filter the first ``ready`` pending samples of the running piece; keep the rest."""
        piece = self.piece
        p = self.pending
        new = p.take(0, ready)
        tail = piece.tail
        # the kept samples lead the block: the kernel's first step looks back two samples, and
        # the block's last TAIL are the next tail, with no second join of tail and block
        block = new if tail is None else tail.join(new)
        k0 = 0 if tail is None else len(tail)
        n = len(block)
        s0, s1 = piece.index, piece.index + ready
        if block.mag is not None:
            if piece.delays is not None:
                # the points' lags reach DELAY_BEFORE samples back and DELAY_AFTER forward
                ahead = p.take(0, ready if piece_end else min(len(p), ready + magnetic.DELAY_AFTER))
                w = ahead.gyro if tail is None else np.concatenate([tail.gyro, ahead.gyro])
                m = ahead.mag if tail is None else np.concatenate([tail.mag, ahead.mag])
                offset = s0 - (0 if tail is None else len(tail))
                end = s1 if piece_end else s1 + magnetic.DELAY_AFTER
                d = piece.delays.delays(w, m, offset, s0, s1, end)
                delay = d if k0 == 0 else np.concatenate((np.zeros(k0), d))
            else:
                delay = np.full(n, piece.fixed_delay)
            mag, mag_ok = block.mag, block.mag_ok
        else:
            delay = np.zeros(1)
            mag, mag_ok = np.zeros((n, 3)), np.zeros(n, np.bool_)
        out = FusionResult.empty(n)
        eskf_forward(block.t, block.gyro, block.acc, mag, delay,
                     block.offset if block.offset is not None else np.zeros((0, 3)), block.acc_ok, mag_ok, block.sat,
                     piece.state, k0, piece.coefficients, out.q, out.bias, out.epsilon, out.innovation, out.nis,
                     out.flags, out.attitude_var, np.empty((0, 2)), np.empty((0, 21), np.float32))
        result = out.rows(k0, n)
        if piece.reset and s0 == 0:
            result.flags[0] |= FLAG_RESET
        piece.index = s1
        # the last TAIL samples filtered: copies, not views that would hold the whole block
        piece.tail = block.take(max(0, n - TAIL), n).copy()
        self.pending = p.take(ready, len(p)) if ready < len(p) else None
        if piece_end:
            self.piece = None
        return result
