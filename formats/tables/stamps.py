"""What an import did to one file's stamps, counted: the summary line and the metadata record.

Each file of an import gets one ``armtrack.import.stamps`` record (docs/conventions.md) holding
the policy for stamps repeated with other values (``--repeated-stamps``), the rows read and
kept, the repeated rows and repeated stamps dropped, the rows sorted into time order, and the
gaps left in the stamps kept (steps longer than ``GAP_FACTOR`` median steps, as ``armtrack info``
counts them). Gaps are counted, never filled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.device.timing import GAP_FACTOR, StampRepair, sample_timing

STAMPS_RECORD = "armtrack.import.stamps"


@dataclass(frozen=True)
class FileStamps:
    """One file's stamps through an import (counts of rows; times in seconds).

    policy: what was done with stamps repeated with other values (a name of
        armtrack.device.timing.REPEATED_STAMPS); rows: data rows read; kept: rows written;
    repeated_rows: rows dropped as exact repeats of the row before (same stamp, same values);
    repeated_stamps: stamps that came with other values, one row of each kept;
    repeated_stamp_rows_dropped: the other rows of those stamps; reordered: rows moved into time order;
    gaps: steps of the kept stamps longer than GAP_FACTOR median steps; median_step_s, largest_gap_s
        (0 without gaps).
    """

    file: str
    policy: str
    rows: int
    kept: int
    repeated_rows: int
    repeated_stamps: int
    repeated_stamp_rows_dropped: int
    reordered: int
    gaps: int
    median_step_s: float
    largest_gap_s: float

    @classmethod
    def of(cls, file: str, policy: str, rows: int, repair: StampRepair, t_kept_ns: np.ndarray) -> "FileStamps":
        timing = sample_timing(t_kept_ns)
        return cls(file, policy, rows, len(repair.keep), repair.repeats, repair.repeated_stamps,
                   repair.stamp_rows_dropped, repair.reordered, timing.gaps, timing.dt_median_s,
                   timing.largest_gap_s)

    def eventful(self) -> bool:
        """Whether anything was dropped, sorted or found missing (else the summary leaves the file out)."""
        return bool(self.kept != self.rows or self.reordered or self.gaps)

    def to_text(self) -> str:
        """The summary line: ``FILE: N rows, M kept; ...`` with one clause per thing that happened."""
        parts = []
        if self.repeated_rows:
            parts.append(f"{self.repeated_rows} repeated rows dropped")
        if self.repeated_stamps:
            which = self.policy.removeprefix("keep-")
            parts.append(f"{self.repeated_stamps} stamps repeated with other values, the {which} row of each kept "
                         f"({self.repeated_stamp_rows_dropped} rows dropped)")
        if self.reordered:
            parts.append(f"{self.reordered} rows put in time order")
        if self.gaps:
            parts.append(f"{self.gaps} gaps (steps over {GAP_FACTOR:g} x the median {self.median_step_s * 1e3:.3f} ms, "
                         f"the longest {self.largest_gap_s:.3f} s) left as gaps")
        return f"{self.file}: {self.rows} rows, {self.kept} kept" + "".join(f"; {p}" for p in parts)

    def record(self, segment: str) -> dict[str, str]:
        """The ``armtrack.import.stamps`` record's values (strings, as MCAP metadata holds them)."""
        return {
            "segment": segment,
            "file": self.file,
            "repeated_stamps_policy": self.policy,
            "rows": str(self.rows),
            "kept": str(self.kept),
            "repeated_rows": str(self.repeated_rows),
            "repeated_stamps": str(self.repeated_stamps),
            "repeated_stamp_rows_dropped": str(self.repeated_stamp_rows_dropped),
            "reordered": str(self.reordered),
            "gaps": str(self.gaps),
            "gap_factor": f"{GAP_FACTOR:g}",
            "median_step_s": repr(self.median_step_s),
            "largest_gap_s": repr(self.largest_gap_s),
        }
