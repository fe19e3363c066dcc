"""Exporting one topic as a table: what ``armtrack export`` writes."""

from __future__ import annotations

import numpy as np

from armtrack.formats.errors import FormatError
from armtrack.formats.output import atomic_output
from armtrack.formats.sources import read_recording

FORMATS = ("csv", "parquet")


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
        return write_table(table_of(data), fmt, output)
    pa, pq = _pyarrow()
    arrays, constant = {}, []
    zeros = None
    for name, col in flat_columns(data).items():
        if col.dtype == object:
            arrays[name] = pa.array(col.tolist())
        elif len(col) and col.strides == (0,):  # one value for every message (a covariance, mostly)
            # a dictionary of that one value: nothing the size of the column is made but its indices,
            # one array shared by all such columns
            zeros = np.zeros(len(col), np.int8) if zeros is None else zeros
            arrays[name] = pa.DictionaryArray.from_arrays(pa.array(zeros), pa.array(col[:1]))
            constant.append(name)
        else:
            arrays[name] = pa.array(np.ascontiguousarray(col))
    # Dictionaries only where they pay (Parquet's attempt on every float column of unique values
    # was a quarter of the write); the Arrow schema is not stored, so readers see the columns as
    # plain numbers, dictionary-encoded or not.
    with atomic_output(output) as f:
        pq.write_table(pa.table(arrays), f, use_dictionary=constant, store_schema=False)
    return len(data)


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
