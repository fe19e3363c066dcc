"""Whether ``fuse`` uses a segment's magnetometer (``--magnetometer auto|use|ignore``), and what it tells.

``auto`` judges each segment's field over the whole recording before the filters start
(:func:`armtrack.calibration.field_check.judge_field`, on the field as the filter would take it:
raw, or corrected with cal.json): a field that looks uncalibrated is left out (the segment is
fused 6-axis) and the user is told, on stderr, in ``/armtrack/log`` and in the file's
``armtrack.magnetometer`` metadata record, with the evidence in physical units and what to do.
A raw field the recording turned too little to check is used, and that is said too. ``use``
takes the field as it is (the per-sample disturbance gates still apply), ``ignore`` fuses
every segment 6-axis.

How far the heading would have erred is known only with the world's vertical: once the segment
is fused, :class:`HeadingProbe` takes the fused attitude at (a spread of) the field's samples,
whether the recording was streamed or read whole, and the warning gives the 95th percentile.

The judgement takes at most :data:`armtrack.calibration.field_check.MAX_SAMPLES` of a segment's
field samples, the messages at evenly spread places of its topic: the streamed path reads them in a
first pass over the field topics' chunks (about 0.1-0.2 s of one core per recorded hour, lz4's
mostly), the whole path picks them from the topic.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from armtrack.calibration.field_check import MIN_COVERAGE, MIN_SAMPLES, FieldJudgement, heading_errors, judge_field
from armtrack.quaternion import quaternion_conjugate, quaternion_rotate
from armtrack.units import DEG, MICROTESLA

MAGNETOMETER = ("auto", "use", "ignore")
#: the metadata record saying, per segment, whether its field was used and why (JSON values)
RECORD = "armtrack.magnetometer"
#: soft iron worth naming: its matrix stretches one axis this much more than another
SOFT_IRON_RATIO = 1.05

CALIBRATE = ("calibrate it (armtrack calibrate fit on a recording with a calibration motion, then fuse with "
             "--cal cal.json)")


@dataclass
class FieldDecision:
    """One segment's field: mode (MAGNETOMETER), used, the judgement (auto), whether the field was
    corrected before it was judged (cal.json or a calibrated topic), and the heading error the
    fit implies (deg, 95th percentile; known once the segment is fused)."""

    segment: str
    mode: str
    used: bool
    judgement: FieldJudgement | None = None
    corrected: bool = False
    heading_error_deg: float | None = None
    probe: "HeadingProbe | None" = field(default=None, repr=False)

    @property
    def reason(self) -> str:
        if self.mode != "auto":
            return f"--magnetometer {self.mode}"
        return {"calibrated": "the field looks calibrated", "uncalibrated": "the field looks uncalibrated",
                "unchecked": "the calibration could not be checked"}[self.judgement.verdict]

    def warning(self) -> str | None:
        """The line for stderr and /armtrack/log, or None."""
        j = self.judgement
        if j is None:
            return None
        if j.verdict == "uncalibrated":
            lo, hi = (v / MICROTESLA for v in j.norm_range)
            iron = f"a hard iron of about {np.linalg.norm(j.hard_iron) / MICROTESLA:.0f} uT"
            ratio = _stretch(j)
            if ratio >= SOFT_IRON_RATIO:
                iron += f" and soft iron stretching one axis {ratio:.2f}x"
            heading = (f": heading errors up to ~{self.heading_error_deg:.0f} deg" if self.heading_error_deg is not None
                       else "")
            return (f"{self.segment}: the magnetometer looks uncalibrated: its norm varies {lo:.0f}-{hi:.0f} uT with "
                    f"the orientation, as {iron} makes it{heading}; fused without it (6-axis: the heading drifts "
                    f"with the gyro). To use it, {CALIBRATE}, or fuse with --magnetometer use to take it as it is")
        if j.verdict == "unchecked" and not self.corrected and j.samples >= MIN_SAMPLES:
            return (f"{self.segment}: the magnetometer's calibration could not be checked: the sensor turned through "
                    f"{j.coverage:.0%} of the directions ({MIN_COVERAGE:.0%} needed to tell a hard iron from the "
                    f"field); its field is used as it is. If the heading matters, {CALIBRATE}, or fuse with "
                    f"--magnetometer ignore")
        return None

    def record(self) -> dict:
        """The segment's entry of the RECORD metadata (a JSON object)."""
        out = {"mode": self.mode, "used": self.used, "reason": self.reason, "field_corrected": self.corrected}
        j = self.judgement
        if j is not None:
            out.update(verdict=j.verdict, samples=j.samples, coverage=round(j.coverage, 3))
            if np.isfinite(j.norm_range[0]):
                out["norm_uT"] = [round(v / MICROTESLA, 2) for v in j.norm_range]
                out["norm_spread_percent"] = round(100 * j.norm_spread, 2)
            if j.hard_iron is not None:
                out.update(model=j.model, hard_iron_uT=[round(v / MICROTESLA, 2) for v in j.hard_iron],
                           soft_iron_stretch=round(_stretch(j), 3),
                           fitted_spread_percent=round(100 * j.fitted_spread, 2),
                           direction_error_deg=round(j.direction_error_deg, 2))
        if self.heading_error_deg is not None:
            out["heading_error_deg"] = round(self.heading_error_deg, 1)
        return out

    def finish(self) -> None:
        """Take the heading error from the probe, once the segment is fused."""
        if self.probe is not None:
            errors = self.probe.heading_errors(self.judgement)
            if len(errors):
                self.heading_error_deg = float(np.percentile(np.abs(errors), 95) / DEG)


def decide(segment: str, mode: str, t_ns: np.ndarray | None, values: np.ndarray | None,
           corrected: bool) -> FieldDecision:
    """The decision for a segment with a field, from its samples as the filter takes them (stamps
    (m,) ns, values (m, 3) T, finite; needed for ``auto`` only)."""
    if mode != "auto":
        return FieldDecision(segment, mode, mode == "use", corrected=corrected)
    j = judge_field(values)
    d = FieldDecision(segment, mode, j.verdict != "uncalibrated", j, corrected)
    if j.verdict == "uncalibrated":
        d.probe = HeadingProbe(t_ns, values)
    return d


def metadata(decisions: dict[str, FieldDecision]) -> dict[str, str]:
    return {seg: json.dumps(d.record(), sort_keys=True) for seg, d in sorted(decisions.items())}


def _stretch(j: FieldJudgement) -> float:
    eig = np.linalg.eigvalsh(j.soft_iron)
    return float(eig.max() / eig.min())


class HeadingProbe:
    """The fused attitude at the field samples judged (stamps (k,) ns, increasing, values (k, 3)):
    each at the first IMU sample at or after the field sample (the last IMU sample for any later),
    as the heading updates are placed. Fed the fused segment in blocks (:meth:`push`, in order)
    or whole."""

    def __init__(self, t_ns: np.ndarray, values: np.ndarray):
        self.t = np.asarray(t_ns, np.int64)
        self.field = np.asarray(values, float)
        self.q = np.full((len(self.t), 4), np.nan)
        self.done = 0  # targets placed so far (they are in time order)
        self.last_q: np.ndarray | None = None

    def push(self, t_ns: np.ndarray, q: np.ndarray) -> None:
        """A block of the fused segment: IMU stamps (k,) ns and attitudes (k, 4), after the blocks before."""
        if not len(t_ns):
            return
        end = int(np.searchsorted(self.t, t_ns[-1], side="right"))
        if end > self.done:
            at = np.searchsorted(t_ns, self.t[self.done:end], side="left")
            self.q[self.done:end] = q[at]
            self.done = end
        self.last_q = q[-1]

    def heading_errors(self, judgement: FieldJudgement) -> np.ndarray:
        """(k,) rad, as :func:`armtrack.calibration.field_check.heading_errors` says, at the probe's samples."""
        q = self.q.copy()
        if self.last_q is not None:
            q[self.done:] = self.last_q
        ok = np.isfinite(q).all(axis=1)
        up = quaternion_rotate(quaternion_conjugate(q[ok]), np.broadcast_to([0.0, 0.0, 1.0], (int(ok.sum()), 3)))
        return heading_errors(self.field[ok], up, judgement)

