"""Writers for OpenSim's text files: joint angles as a Storage (.sto) motion, positions as TRC markers.

- **Storage (.sto), version 1**: a tab-separated table with a short header ending in
  ``endheader``, a ``time`` column and one column per coordinate. OpenSim reads it as a motion
  (GUI: File > Load Motion; API: ``Storage``, ``TimeSeriesTable``), and its tools take it as
  coordinate data. :func:`write_sto` writes joint angles, in degrees unless told otherwise.
- **TRC (Track Row Column)**: Motion Analysis Corporation's marker format, five header lines
  (file type, metadata keys and values, marker names, X/Y/Z column labels), an empty line, then
  one row per frame: the 1-based frame number, the time and x, y, z of every marker. OpenSim
  reads it as experimental marker data (Inverse Kinematics, Preview Experimental Data), and so
  do marker viewers such as Mokka. :func:`write_trc` writes positions, in millimetres by default.

Both writers take ``output``: a path (``str`` or ``os.PathLike``; ``"-"`` is stdout), written
through :func:`armtrack.formats.output.atomic_output` so the file appears only once complete, or
a binary file object, written to as it is. Every check runs before anything is written, so bad
input raises :class:`~armtrack.formats.errors.FormatError` (an ``ArmtrackError``) and leaves no
file behind. Numbers are printed with fixed six decimals (1e-6 s for times; 1e-6 deg or rad, or
1e-6 mm or m, for values); NaN is written ``NaN``, which OpenSim reads back as NaN.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence

import numpy as np

from armtrack.formats.errors import FormatError
from armtrack.formats.output import atomic_output

__all__ = ["write_sto", "write_trc", "TRC_UNITS"]

#: units write_trc accepts, and the factor from metres to each
TRC_UNITS = {"mm": 1000.0, "m": 1.0}

_FMT = "%.6f"  # times to 1e-6 s, values to 1e-6 of their unit


def write_sto(output, t_s, names, values, *, in_degrees: bool = True, name: str = "armtrack") -> int:
    """Write joint angles as an OpenSim Storage (.sto) motion file, version 1; returns the rows.

    ``t_s`` (N,) seconds, finite and strictly increasing; ``names`` K column names (no
    whitespace, unique, not ``time``); ``values`` (N, K), in degrees when ``in_degrees`` (the
    header says ``inDegrees=yes``), else radians (``inDegrees=no``). The values are written as
    given: this function converts nothing. NaN (a gap) is written as ``NaN``; infinities are
    refused. ``name`` is the first header line (OpenSim shows it as the motion's name).
    """
    t = _times(t_s, "write_sto", min_rows=1)
    n = t.size
    labels = _labels(names, "column", "write_sto")
    if "time" in labels:
        raise FormatError("write_sto: a column may not be named 'time'; that is the time column")
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.shape != (n, len(labels)):
        raise FormatError(
            f"write_sto: values must have shape (N, K) = ({n}, {len(labels)}) for {n} times and "
            f"{len(labels)} names; got shape {v.shape}"
        )
    _no_infinity(v, "write_sto: values")
    _header_line(name, "write_sto: name")

    header = (
        f"{name}\nversion=1\nnRows={n}\nnColumns={len(labels) + 1}\n"
        f"inDegrees={'yes' if in_degrees else 'no'}\nendheader\n"
        + "\t".join(("time", *labels)) + "\n"
    )
    body = _rows(np.column_stack((t, v)), [_FMT] * (len(labels) + 1))
    _emit(output, header + body, "write_sto")
    return n


def write_trc(output, t_s, markers, *, units: str = "mm", name: str = "armtrack.trc",
              opensim_axes: bool = True) -> int:
    """Write marker positions as a TRC file (what OpenSim and Mokka read); returns the frames.

    ``t_s`` (N,) seconds, finite and strictly increasing, N >= 2 (the data rate comes from the
    sample spacing); ``markers`` a mapping name -> (N, 3) positions in metres in armtrack's world
    frame, written in the mapping's order. ``units`` is ``"mm"`` (positions times 1000) or
    ``"m"``. The header's DataRate, CameraRate and OrigDataRate are round(1 / median dt) Hz,
    written as an integer (or to 6 significant digits below 0.5 Hz, where rounding would give 0);
    OrigDataStartFrame is 1 and NumFrames = OrigNumFrames = N. Frames are numbered from 1.
    NaN (a marker not seen) is written as ``NaN``; infinities are refused.

    Axes: armtrack's world frame is ENU (x east, y north, z up) while OpenSim's ground frame has
    Y up. With ``opensim_axes=True`` (the default) a position (x, y, z) is written as OpenSim's
    (X, Y, Z) = (y, z, x): X_os points north, Y_os up, Z_os east. That is a proper rotation (a
    cyclic permutation, determinant +1), so handedness and distances are kept and a model
    standing in OpenSim sees the recording upright, facing north along X. With
    ``opensim_axes=False`` the columns are armtrack's x, y, z unchanged.
    """
    t = _times(t_s, "write_trc", min_rows=2)
    n = t.size
    if units not in TRC_UNITS:
        raise FormatError(f"write_trc: units must be one of {', '.join(TRC_UNITS)}; got {units!r}")
    if not isinstance(markers, Mapping) or not markers:
        raise FormatError("write_trc: markers must be a non-empty dict of name -> (N, 3) positions in metres")
    labels = _labels(list(markers), "marker", "write_trc")
    columns = []
    for label, value in zip(labels, markers.values()):
        p = np.asarray(value, dtype=np.float64)
        if p.shape != (n, 3):
            raise FormatError(
                f"write_trc: marker {label!r} must have shape (N, 3) = ({n}, 3) for {n} times; "
                f"got shape {p.shape}"
            )
        _no_infinity(p, f"write_trc: marker {label!r}")
        columns.append(p[:, [1, 2, 0]] if opensim_axes else p)
    _header_line(name, "write_trc: name")

    m = len(labels)
    rate = 1.0 / float(np.median(np.diff(t)))
    rate_text = str(int(round(rate))) if rate >= 0.5 else f"{rate:.6g}"
    header = (
        f"PathFileType\t4\t(X/Y/Z)\t{name}\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
        f"{rate_text}\t{rate_text}\t{n}\t{m}\t{units}\t{rate_text}\t1\t{n}\n"
        "Frame#\tTime\t" + "\t\t\t".join(labels) + "\n"
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, m + 1)) + "\n"
        "\n"
    )
    xyz = np.concatenate(columns, axis=1) * TRC_UNITS[units]
    table = np.column_stack((np.arange(1, n + 1, dtype=np.float64), t, xyz))
    body = _rows(table, ["%d", _FMT] + [_FMT] * (3 * m))
    _emit(output, header + body, "write_trc")
    return n


def _times(t_s, who: str, *, min_rows: int) -> np.ndarray:
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1:
        raise FormatError(f"{who}: t_s must be a 1-D array of times in seconds; got shape {t.shape}")
    if t.size < min_rows:
        need = "at least 2 samples (the data rate comes from their spacing)" if min_rows > 1 else "at least 1 sample"
        raise FormatError(f"{who}: needs {need}; got {t.size}")
    bad = ~np.isfinite(t)
    if bad.any():
        raise FormatError(f"{who}: t_s has {int(bad.sum())} non-finite times (first at row {int(np.argmax(bad))})")
    step = np.diff(t)
    if (step <= 0).any():
        row = int(np.argmax(step <= 0)) + 1
        raise FormatError(
            f"{who}: t_s must be strictly increasing (OpenSim refuses repeated or backward times); "
            f"row {row} has {t[row]!r} after {t[row - 1]!r}"
        )
    return t


def _labels(names, kind: str, who: str) -> list[str]:
    if isinstance(names, (str, bytes)) or not isinstance(names, Sequence):
        raise FormatError(f"{who}: {kind} names must be a list of strings; got {type(names).__name__}")
    labels = list(names)
    if not labels:
        raise FormatError(f"{who}: needs at least one {kind}")
    for label in labels:
        if not isinstance(label, str) or not label or any(c.isspace() for c in label):
            raise FormatError(
                f"{who}: {kind} name {label!r} must be a non-empty string without whitespace "
                "(the files are tab-separated; use underscores)"
            )
    seen = set()
    for label in labels:
        if label in seen:
            raise FormatError(f"{who}: {kind} name {label!r} appears twice; names must be unique")
        seen.add(label)
    return labels


def _no_infinity(a: np.ndarray, what: str) -> None:
    inf = np.isinf(a)
    if inf.any():
        row = int(np.argwhere(inf)[0][0])
        raise FormatError(f"{what} has {int(inf.sum())} infinite values (first at row {row}); NaN marks a gap")


def _header_line(name, what: str) -> None:
    if not isinstance(name, str) or not name or any(c in name for c in "\t\r\n"):
        raise FormatError(f"{what} must be a non-empty string without tabs or line breaks; got {name!r}")


def _rows(table: np.ndarray, fmt: list[str]) -> str:
    buf = io.StringIO()
    np.savetxt(buf, table, fmt=fmt, delimiter="\t", newline="\n")
    # numpy prints NaN as "nan" (also for -NaN); OpenSim's own files say NaN. No other token
    # in the rows has those letters, so a plain replace is exact.
    return buf.getvalue().replace("nan", "NaN")


def _emit(output, text: str, who: str) -> None:
    data = text.encode("utf-8")
    if isinstance(output, (str, os.PathLike)):
        with atomic_output(output) as f:
            f.write(data)
        return
    if isinstance(output, io.TextIOBase) or not hasattr(output, "write"):
        raise FormatError(f"{who}: output must be a path or a binary file object; got {type(output).__name__}")
    output.write(data)
