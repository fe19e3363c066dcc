"""The smoother of one IMU, fed a recording in blocks: offline, in bounded memory.

:class:`BlockSmoother` takes the samples as they come (:meth:`~BlockSmoother.push`) and keeps
them in a :class:`~armtrack.fusion.block_store.BlockStore`; :meth:`~BlockSmoother.finish`
smooths, and gives the estimates back a block at a time, in forward time order. The result is
the same, to the bit, however the recording is cut into pushes and whatever the store's block
size: :func:`armtrack.fusion.filter.estimate_orientation` with ``smoother=True`` is one push and
a finish, its blocks kept in memory.

A recording is smoothed piece by piece (a piece ends at a sampling gap longer than
``reinit_gap_s``, as forwards: the attitude after it is unknown), each in passes over the store:

1. the nominal sample interval (the median of the piece's intervals), the magnetometer's
   delay, from the whole piece (:func:`armtrack.fusion.magnetic.delay_of_blocks`), and, with
   ``smoother_measured_gyro_noise``, the gyro's noise where it is quietest
   (:func:`armtrack.fusion.gyro_noise.quiet_noise_density`);
2. a forward pass with the reference field of the piece's first 2 s, learned as it goes,
   keeping each sample's estimate, its covariance P and its field's norm and dip;
3. the reference field as the mode of those fields, and the disturbed intervals, judged from
   both ends (:class:`armtrack.fusion.magnetic.DisturbedIntervals`);
4. where the forward pass used a field sample so judged, a second forward pass without them;
5. the Rauch-Tung-Striebel pass backwards (:func:`armtrack.fusion.rts.rts_backward`), a block
   at a time, each seeded with the smoothed state of the first sample of the block after it.

What it keeps, per sample, in the store: its inputs (:func:`bytes_per_sample`), the forward
pass's estimate, P (float32) and field, and the smoothed attitude and bias. In memory: the
samples of the block being filled, a block or two while a pass runs, the first
``max(init_window_s, 2 s)`` of the piece being smoothed, and per piece a few numbers; the
judgement of the field adds the disturbed intervals (16 bytes each, at most one per
``disturbance_island_s``) and the delay's residuals (at most 5,000 x 15 values), and the gyro's
measured noise one number per second of the piece.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from itertools import repeat

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.fusion import magnetic
from armtrack.fusion.block_store import BlockStore
from armtrack.fusion.coefficients import NO_FIELD, coefficients
from armtrack.fusion.ekf_steps import Coefficients
from armtrack.fusion.gyro_noise import quiet_noise_density
from armtrack.fusion.kernel import FLAG_MAG_USED, FLAG_RESET, eskf_forward, initial_state
from armtrack.fusion.first_attitude import ALIGNED_WINDOW_S, first_state
from armtrack.fusion.result import FusionResult
from armtrack.fusion.rows import Rows
from armtrack.fusion.rts import rts_backward
from armtrack.fusion.selection import median_of_blocks
from armtrack.fusion.settings import DEG, SAMPLING, FusionSettings
from armtrack.fusion.stream import REFERENCE_WINDOW_S, Samples, checked_block, piece_cut

#: samples per block in the store (about 2.7 min at 200 Hz, a few MB a block), as fuse's blocks
BLOCK_SAMPLES = 1 << 15
#: the columns a forward pass keeps per sample, and what it gives: FusionResult's
FORWARD = ("q", "bias", "epsilon", "innovation", "nis", "flags", "attitude_var")
#: bytes per sample of each stream kept: the inputs' fixed part (t, gyro, acc, acc_ok, mag_ok, the
#: gyro's three saturation flags), a field or a world-frame offset (3 float64 each), the forward
#: pass (FORWARD), its P (21 float32), its field's norm and dip, the smoothed q and bias
INPUT_BYTES, VECTOR_BYTES = 8 + 24 + 24 + 1 + 1 + 3, 24
FORWARD_BYTES, P_BYTES, FIELD_BYTES, SMOOTHED_BYTES = 32 + 24 + 8 + 24 + 8 + 1 + 24, 21 * 4, 16, 32 + 24


def input_bytes(has_mag: bool, acc_world_offset: bool = False, extra: int = 0) -> int:
    """Bytes per sample of a :class:`BlockSmoother`'s inputs in its store (``extra``: those of the
    columns kept with each sample)."""
    return INPUT_BYTES + VECTOR_BYTES * (has_mag + acc_world_offset) + extra


def bytes_per_sample(has_mag: bool, acc_world_offset: bool = False, extra: int = 0) -> int:
    """The most a :class:`BlockSmoother` holds in its store at once, bytes per sample: its inputs,
    a forward pass and its P, and the field or the smoothed states (the field goes before the pass
    backwards; a second forward pass replaces the first). 720,000 times this per hour at 200 Hz."""
    return input_bytes(has_mag, acc_world_offset, extra) + FORWARD_BYTES + P_BYTES + max(FIELD_BYTES * has_mag,
                                                                                         SMOOTHED_BYTES)


def output_bytes(has_mag: bool, acc_world_offset: bool = False, extra: int = 0) -> int:
    """What it still holds, bytes per sample, while its estimates are read: its inputs, the
    forward pass and the smoothed states (P goes once the pass backwards is done)."""
    return input_bytes(has_mag, acc_world_offset, extra) + FORWARD_BYTES + SMOOTHED_BYTES


@dataclass
class _Piece:
    """A piece of the recording in the store: its number, samples and streams' prefix."""

    index: int
    name: str
    n: int = 0
    last_t: float | None = None

    def stream(self, what: str) -> str:
        return f"{self.name}/{what}"


class BlockSmoother:
    """The offline smoother of one IMU (see the module docstring).

    settings: :class:`FusionSettings`; has_mag: whether field samples will be given (every push
    the same); store: where the samples and the passes' results are kept (the caller's: it
    closes it); acc_world_offset: whether each push gives a world-frame acceleration to remove
    (the elbow's); q0: the initial attitude (the recording is then one piece; default: from the
    first samples of each piece); key: the prefix of this smoother's streams in the store
    (several smoothers may share one); keep: names of further per-sample arrays that each push
    gives (``push(..., name=array)``), kept with the samples and given back with the estimates;
    block_samples: samples per block in the store (at least 2).
    """

    def __init__(self, settings: FusionSettings, *, has_mag: bool, store: BlockStore, acc_world_offset: bool = False,
                 q0=None, key: str = "smoother", keep: Sequence[str] = (), block_samples: int = BLOCK_SAMPLES):
        if settings.gyro_sampling not in SAMPLING:
            raise ArmtrackError(f"gyro_sampling must be one of {', '.join(SAMPLING)}, not {settings.gyro_sampling!r}")
        if block_samples < 2:
            raise ValueError("a store's block holds at least 2 samples (the next block's steps reach 2 back)")
        self.settings = settings
        self.has_mag = has_mag
        self.has_offset = acc_world_offset
        self.store = store
        self.q0 = q0
        self.key = key
        self.keep = tuple(keep)
        self.block_samples = block_samples
        self.pending: Rows | None = None  # pushed, not yet in the store
        self.last_t: float | None = None
        self.pieces: list[_Piece] = []
        self.open: _Piece | None = None  # the piece being filled
        self.finished = False

    @property
    def inputs(self) -> tuple[str, ...]:
        """The columns of a piece's inputs in the store (Samples' names, those given)."""
        names = [k for k in Samples.NAMES if (k != "mag" or self.has_mag) and (k != "offset" or self.has_offset)]
        return tuple(names) + self.keep

    # --- feeding ---------------------------------------------------------------------------

    def push(self, t_s, gyro, acc, mag=None, *, acc_world_offset=None, acc_ok=None, mag_ok=None, gyro_saturated=None,
             **kept) -> None:
        """Add samples, as :meth:`armtrack.fusion.stream.ForwardFilter.push` takes them, and the
        columns named in ``keep``; nothing comes back before :meth:`finish`. A store in memory
        may keep the very arrays given: do not change them until their estimates are back."""
        if self.finished:
            raise ArmtrackError("the smoother has finished: push every sample before finish()")
        block = checked_block(t_s, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_saturated,
                              has_mag=self.has_mag, has_offset=self.has_offset, last_t=self.last_t)
        n = len(block)
        if set(kept) != set(self.keep):
            raise ArmtrackError(f"each block gives the kept columns {', '.join(self.keep) or 'none'}, "
                                f"not {', '.join(sorted(kept)) or 'none'}")
        for name, v in kept.items():
            if len(v) != n:
                raise ArmtrackError(f"the kept column {name} has {len(v)} rows for {n} samples")
        if not n:
            return
        self.last_t = float(block.t[-1])
        rows = Rows(**block.columns(), **{k: np.asarray(v) for k, v in kept.items()})
        self.pending = rows if self.pending is None else self.pending.join(rows)
        self._settle(final=False)

    def finish(self, rows: Sequence[str] = ("t",)) -> Iterator[tuple[Rows, FusionResult]]:
        """The estimates of every sample, in order, a block at a time: (the inputs named in
        ``rows`` (those of :attr:`inputs`), their FusionResult). The passes run as the blocks
        are asked for; each piece's streams leave the store once it is given back."""
        if self.finished:
            raise ArmtrackError("the smoother has finished: its estimates are given once")
        self.finished = True
        self._settle(final=True)
        if sum(p.n for p in self.pieces) < 2:
            raise ArmtrackError("fusion needs at least 2 samples of gyro and accelerometer, (n, 3) each")
        unknown = set(rows) - set(self.inputs)
        if unknown:
            raise ArmtrackError(f"no input column {', '.join(sorted(unknown))}; there are {', '.join(self.inputs)}")
        return self._results(tuple(rows))

    def _settle(self, final: bool) -> None:
        """Put the pending samples into the store: whole blocks, and a piece's last block once a
        gap (or the end) closes it."""
        while self.pending is not None and len(self.pending):
            p = self.pending
            if self.open is None:
                self.open = _Piece(len(self.pieces), f"{self.key}/{len(self.pieces)}")
                self.pieces.append(self.open)
            cut, undecided = self._cut(p, final)
            if cut is not None or final:
                end = cut if cut is not None else len(p)
                self._store(p.take(0, end))
                self.open = None
                self.pending = p.take(end)
                continue
            ready = len(p) if undecided is None else undecided
            whole = ready - ready % self.block_samples
            self._store(p.take(0, whole))
            self.pending = p.take(whole)
            break

    def _cut(self, p: Rows, final: bool) -> tuple[int | None, int | None]:
        """(where a gap cuts the pending samples into a new piece, where an undecided gap lies),
        as forwards (:func:`armtrack.fusion.stream.piece_cut`); with q0 the recording is one piece."""
        if self.q0 is not None:
            return None, None
        return piece_cut(self.open.last_t, p["t"], self.open.n, self.settings.reinit_gap_s, final)

    def _store(self, rows: Rows) -> None:
        """Samples of the open piece into its inputs' stream, in blocks of block_samples (the
        last one shorter: the piece's last)."""
        piece = self.open
        if len(rows) and not piece.n and self.store.count(piece.stream("in")):
            raise ValueError(f"the store already holds streams under {self.key!r}: give each smoother its own key")
        for a in range(0, len(rows), self.block_samples):
            block = rows.take(a, a + self.block_samples)
            self.store.append(piece.stream("in"), {k: np.ascontiguousarray(v) for k, v in block.columns.items()
                                                   if v is not None})
            piece.n += len(block)
            piece.last_t = float(block["t"][-1])

    # --- smoothing -------------------------------------------------------------------------

    def _results(self, rows: tuple[str, ...]) -> Iterator[tuple[Rows, FusionResult]]:
        for piece in self.pieces:
            forward = self._passes(piece)
            first = True
            for inputs, f, sm in zip(self.store.blocks(piece.stream("in"), rows), self.store.blocks(forward),
                                     self.store.blocks(piece.stream("smoothed"), reverse=True)):
                flags = f["flags"]
                if first and piece.index > 0:  # after a long gap the attitude started afresh
                    flags = flags.copy()
                    flags[0] |= FLAG_RESET
                first = False
                yield Rows(**inputs), FusionResult(sm["q"], sm["bias"], f["epsilon"], f["innovation"], f["nis"], flags,
                                                   f["attitude_var"])
            for what in ("in", "forward", "forward2", "P", "P2", "smoothed"):
                self.store.drop(piece.stream(what))

    def _passes(self, piece: _Piece) -> str:
        """Smooth a piece in the store; returns the stream of the forward pass smoothed."""
        s = self.settings
        dt = median_of_blocks(lambda: self._intervals(piece))
        if s.smoother_measured_gyro_noise:
            density = quiet_noise_density(lambda: (b["gyro"] for b in self.store.blocks(piece.stream("in"), ("gyro",))),
                                          dt)
            s = replace(s, gyro_noise_density=min(s.gyro_noise_density, density))
        head = self._head(piece, max(s.init_window_s, ALIGNED_WINDOW_S, REFERENCE_WINDOW_S if self.has_mag else 0.0))
        c = coefficients(s, NO_FIELD, False, dt, smoother=True)
        q0, P0 = first_state(s, c, head["t"], head["gyro"], head["acc"], head["mag"] if self.has_mag else None, self.q0)
        if not self.has_mag:
            self._forward(piece, c, 0.0, q0, P0, "forward", "P")
            return self._backward(piece, c, "forward", "P")
        delay = s.mag_delay_s if s.mag_delay_s is not None else magnetic.delay_of_blocks(
            lambda: ((b["gyro"], b["mag"]) for b in self.store.blocks(piece.stream("in"), ("gyro", "mag"))), piece.n, dt)
        # the forward pass with the reference field of the first samples, learned on
        first = head["t"] < head["t"][0] + REFERENCE_WINDOW_S
        ref = magnetic.field_reference(*magnetic.field_of(
            magnetic.undelay(head["gyro"][first], head["mag"][first], delay), head["acc"][first]))
        c = coefficients(s, ref, True, dt, smoother=True)
        self._forward(piece, c, delay, q0, P0, "forward", "P", keep_field=True)
        # the field of every sample, seen from that pass's inclination, judged over the piece
        ref = magnetic.field_reference_of_blocks(lambda: self._fields(piece))
        finder = magnetic.DisturbedIntervals(s.field_norm_tol, s.dip_tol_deg * DEG, s.disturbance_band,
                                             s.disturbance_margin_s, s.disturbance_island_s)
        for t, norm, dip in self._fields(piece, with_time=True):
            finder.push(t, np.abs(norm - ref.norm) / ref.norm, np.abs(dip - ref.dip))
        disturbed = finder.finish()
        used = False
        for b, f, fl in zip(self.store.blocks(piece.stream("in"), ("t",)), self.store.blocks(piece.stream("field"),
                            ("norm",)), self.store.blocks(piece.stream("forward"), ("flags",))):
            bad = np.isfinite(f["norm"]) & magnetic.in_intervals(b["t"], disturbed)
            if (bad & ((fl["flags"] & FLAG_MAG_USED) > 0)).any():
                used = True
                break
        if not used:
            self.store.drop(piece.stream("field"))
            return self._backward(piece, c, "forward", "P")
        # the forward pass used a field judged disturbed: again, without those samples
        self.store.drop(piece.stream("forward"))
        self.store.drop(piece.stream("P"))
        c = coefficients(s, ref, False, dt, smoother=True)
        self._forward(piece, c, delay, q0, P0, "forward2", "P2", disturbed=disturbed)
        self.store.drop(piece.stream("field"))
        return self._backward(piece, c, "forward2", "P2")

    def _intervals(self, piece: _Piece) -> Iterator[np.ndarray]:
        """The piece's sample intervals, s, a block at a time (as np.diff over the whole)."""
        last = None
        for b in self.store.blocks(piece.stream("in"), ("t",)):
            t = b["t"]
            yield np.diff(t) if last is None else np.diff(np.r_[last, t])
            last = t[-1]

    def _fields(self, piece: _Piece, with_time: bool = False):
        """Each field sample's norm and dip (rad), as the forward pass saw them (with their times)."""
        blocks = self.store.blocks(piece.stream("field"))
        times = self.store.blocks(piece.stream("in"), ("t",)) if with_time else repeat(None)
        for f, b in zip(blocks, times):
            norm, dip, t = f["norm"], f["dip"], b["t"] if with_time else None
            seen = np.isfinite(norm)
            if not seen.all():  # views where every IMU sample has a field (the rule), else copies
                norm, dip, t = norm[seen], dip[seen], t[seen] if with_time else None
            yield (t, norm, dip) if with_time else (norm, dip)

    def _head(self, piece: _Piece, window_s: float) -> dict[str, np.ndarray]:
        """The piece's samples from its first to at least ``window_s`` after it."""
        names = ("t", "gyro", "acc") + (("mag",) if self.has_mag else ())
        parts: list[dict[str, np.ndarray]] = []
        for b in self.store.blocks(piece.stream("in"), names):
            parts.append(b)
            if b["t"][-1] >= parts[0]["t"][0] + window_s:
                break
        return {k: np.concatenate([p[k] for p in parts]) for k in names}

    def _forward(self, piece: _Piece, c: Coefficients, delay: float, q0, P0, forward: str, covariance: str,
                 keep_field: bool = False, disturbed: np.ndarray | None = None) -> None:
        """A forward pass from q0 and P0 over the piece into the streams ``forward`` (FORWARD) and
        ``covariance`` (P), and with ``keep_field`` the field's ("field": norm, dip, rad); field
        samples in the ``disturbed`` intervals (with a field reading) left out."""
        s = self.settings
        names = tuple(k for k in self.inputs if k not in self.keep)
        mag_delay = np.atleast_1d(np.asarray(delay, float))
        blocks = self.store.blocks(piece.stream("in"), names)
        fields = self.store.blocks(piece.stream("field"), ("norm",)) if disturbed is not None else repeat(None)
        state = tail = None
        for b, f in zip(blocks, fields):
            if disturbed is not None:
                b["mag_ok"] = b["mag_ok"] & ~(np.isfinite(f["norm"]) & magnetic.in_intervals(b["t"], disturbed))
            if state is None:
                state = initial_state(q0, np.zeros(3), P0, b["gyro"][0], b["acc"][0], c)
                x, k0 = b, 0
            else:  # the two samples before, which the first step's rotation increment reads
                x, k0 = {k: np.concatenate([tail[k], b[k]]) for k in names}, 2
            n = len(x["t"])
            if self.has_mag:
                mag, mag_ok = x["mag"], x["mag_ok"]
            else:
                mag, mag_ok = np.zeros((n, 3)), np.zeros(n, np.bool_)
            out = FusionResult.empty(n)
            field = np.empty((n if keep_field else 0, 2))
            p_store = np.empty((n, 21), np.float32)
            eskf_forward(x["t"], x["gyro"], x["acc"], mag, mag_delay, x["offset"] if self.has_offset else np.zeros((0, 3)),
                         x["acc_ok"], mag_ok, x["sat"], state, k0, c, out.q, out.bias, out.epsilon, out.innovation,
                         out.nis, out.flags, out.attitude_var, field, p_store)
            self.store.append(piece.stream(forward), {k: getattr(out, k)[k0:] for k in FORWARD})
            self.store.append(piece.stream(covariance), {"P": p_store[k0:]})
            if keep_field:  # NaN where no field sample was seen
                self.store.append(piece.stream("field"), {"norm": field[k0:, 0].copy(),
                                                          "dip": np.arcsin(np.clip(field[k0:, 1], -1.0, 1.0))})
            tail = {k: x[k][n - 2:] for k in names}

    def _backward(self, piece: _Piece, c: Coefficients, forward: str, covariance: str) -> str:
        """The RTS pass over the piece, a block at a time from its end, into "smoothed" (q, bias;
        its blocks last first); P then goes. Returns the forward pass's stream."""
        blocks = zip(self.store.blocks(piece.stream("in"), ("t", "gyro", "sat"), reverse=True),
                     self.store.blocks(piece.stream(forward), ("q", "bias"), reverse=True),
                     self.store.blocks(piece.stream(covariance), reverse=True))
        current = next(blocks, None)
        after = None  # the first sample of the block after: t, gyro, sat, smoothed q and bias
        while current is not None:
            before = next(blocks, None)  # the block before, whose last two samples the first step reads
            (b, f, p) = current
            m = len(b["t"])
            k0 = 0 if before is None else 2
            head = [] if before is None else [before[0]]
            t = np.concatenate([h["t"][-2:] for h in head] + [b["t"]] + ([after[0]] if after else []))
            gyro = np.concatenate([h["gyro"][-2:] for h in head] + [b["gyro"]] + ([after[1]] if after else []))
            sat = np.concatenate([h["sat"][-2:] for h in head] + [b["sat"]] + ([after[2]] if after else []))
            n = len(t)
            q_s, b_s = np.empty((n, 4)), np.empty((n, 3))
            if after:
                q_s[-1], b_s[-1] = after[3], after[4]
            rts_backward(t, gyro, sat, f["q"], f["bias"], p["P"], c, q_s, b_s, k0, after is not None)
            self.store.append(piece.stream("smoothed"), {"q": q_s[k0:k0 + m], "bias": b_s[k0:k0 + m]})
            after = (t[k0:k0 + 1], gyro[k0:k0 + 1], sat[k0:k0 + 1], q_s[k0], b_s[k0])
            current = before
        self.store.drop(piece.stream(covariance))
        return piece.stream(forward)
