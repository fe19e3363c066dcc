"""Exporting one topic as a table: what ``armtrack export`` writes."""

from __future__ import annotations

import numpy as np

from armtrack.formats.errors import FormatError
from armtrack.formats.output import atomic_output
from armtrack.formats.sources import read_recording

FORMATS = ("csv", "parquet")
#: the format an output's extension names
EXTENSIONS = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}


def format_for(output: str, fmt: str | None) -> str:
    """The format asked for, or the one the output's name says (csv for stdout or no extension);
    a format that contradicts the extension is refused (a .parquet file of CSV text would mislead)."""
    import os

    named = EXTENSIONS.get(os.path.splitext(str(output))[1].lower())
    if fmt is None:
        return named or "csv"
    if named is not None and named != fmt:
        raise FormatError(f"--format {fmt} but the output {output} is named as {named}; change one of them")
    return fmt


def flat_columns(data) -> dict[str, np.ndarray]:
    """A decoded topic (TopicData) as flat columns: t_ns, t_s, log_time_ns, then one per scalar
    field (:meth:`TopicData.scalar_columns`), then the strings that vary per message."""
    t_ns = np.asarray(data.t, np.int64)
    flat: dict[str, np.ndarray] = {"t_ns": t_ns, "t_s": t_ns * 1e-9, "log_time_ns": data.log_time,
                                   **data.scalar_columns()}
    for key, value in data.strings.items():
        if isinstance(value, np.ndarray):  # varies per message: keep it as a column
            flat[key] = value
    return flat


def table_of(data):
    """A decoded topic (TopicData) as a flat pandas DataFrame (:func:`flat_columns`)."""
    import pandas as pd

    return pd.DataFrame(flat_columns(data))


def topic_table(source, topic: str):
    """One topic of a recording (MCAP file or ROS 2 bag) as :func:`table_of` gives it."""
    return table_of(read_recording(source, [topic]).topic(topic))


def write_topic_table(data, fmt: str, output) -> int:
    """Write a decoded topic as CSV or Parquet (atomically); returns the number of rows.

    Parquet goes straight from the columns to pyarrow, without a DataFrame between (pandas
    is not even imported): the table costs what its column copies cost.
    """
    if fmt not in FORMATS:
        raise FormatError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt != "parquet":
        if _has_pyarrow() and not any(isinstance(v, np.ndarray) for v in data.strings.values()):
            return _write_csv_arrow(data, output)  # several times faster than pandas' writer
        return write_table(table_of(data), fmt, output)  # strings per message: pandas quotes them
    pa, pq = _pyarrow()
    arrays, constant = _arrow_columns(flat_columns(data), lambda value: value)
    # Dictionaries only where they pay (Parquet's attempt on every float column of unique values
    # was a quarter of the write); the Arrow schema is not stored, so readers see the columns as
    # plain numbers, dictionary-encoded or not.
    with atomic_output(output) as f:
        pq.write_table(pa.table(arrays), f, use_dictionary=constant, store_schema=False)
    return len(data)


def _write_csv_arrow(data, output) -> int:
    """The CSV that pandas writes (the same header, shortest round-trip floats), by pyarrow's
    writer, from the columns."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    columns = flat_columns(data)
    # a constant column's text once, as pandas writes it (0.0, not 0): nothing formatted per row
    arrays, _ = _arrow_columns(columns, _text)
    table = pa.table(arrays)
    with atomic_output(output) as f:
        f.write((",".join(_csv_field(name) for name in columns) + "\n").encode())
        pcsv.write_csv(table, f, pcsv.WriteOptions(include_header=False, quoting_style="none"))
    return len(data)


def _arrow_columns(columns: dict[str, np.ndarray], constant_value) -> tuple[dict, list[str]]:
    """pyarrow arrays of the columns, and the names of those that hold one value for every
    message (a covariance, mostly): each of those a dictionary of ``constant_value(value)``, so
    that nothing the size of the column is made but its indices, one array shared by all."""
    import pyarrow as pa

    arrays, constant, zeros = {}, [], None
    for name, col in columns.items():
        if col.dtype == object:
            arrays[name] = pa.array(col.tolist())
        elif len(col) and col.strides == (0,):
            zeros = np.zeros(len(col), np.int8) if zeros is None else zeros
            arrays[name] = pa.DictionaryArray.from_arrays(pa.array(zeros), pa.array([constant_value(col[0])]))
            constant.append(name)
        else:
            arrays[name] = pa.array(np.ascontiguousarray(col))
    return arrays, constant


def _has_pyarrow() -> bool:
    import importlib.util

    return importlib.util.find_spec("pyarrow") is not None


def _text(value) -> str:
    return repr(float(value)) if isinstance(value, (float, np.floating)) else str(value)


def _csv_field(text: str) -> str:
    return f'"{text}"' if any(c in text for c in ',"\n') else text


def _pyarrow():
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise FormatError(
            "Parquet export needs pyarrow: pip install 'armtrack[parquet]' (or use --format csv)"
        ) from None
    return pyarrow, pyarrow.parquet


def write_table(df, fmt: str, output) -> int:
    """Write a table as CSV or Parquet (atomically); returns the number of rows."""
    if fmt not in FORMATS:
        raise FormatError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt == "parquet":
        _pyarrow()
    with atomic_output(output) as f:
        if fmt == "csv":
            df.to_csv(f, index=False, lineterminator="\n")  # shortest round-trip floats
        else:
            df.to_parquet(f, index=False)
    return len(df)


def export_topic(source, topic: str, fmt: str, output) -> int:
    """Write one topic as CSV or Parquet; returns the number of rows."""
    if fmt not in FORMATS:
        raise FormatError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    return write_topic_table(read_recording(source, [topic]).topic(topic), fmt, output)
