"""Exporting one topic as a table: what ``armtrack export`` writes."""

from __future__ import annotations

import numpy as np

from armtrack.formats.errors import FormatError
from armtrack.formats.output import atomic_output
from armtrack.formats.sources import read_recording

FORMATS = ("csv", "parquet")


def table_of(data):
    """A decoded topic (TopicData) as a flat pandas DataFrame: t_ns, t_s, then one column per scalar field."""
    df = data.to_dataframe()
    t_ns = df.index.asi8
    df = df.reset_index(drop=True)
    df.insert(0, "t_s", t_ns * 1e-9)
    df.insert(0, "t_ns", t_ns)
    for key, value in data.strings.items():
        if isinstance(value, np.ndarray):  # varies per message: keep it as a column
            df[key] = value
    return df


def topic_table(source, topic: str):
    """One topic of a recording (MCAP file or ROS 2 bag) as :func:`table_of` gives it."""
    return table_of(read_recording(source, [topic]).topic(topic))


def write_table(df, fmt: str, output) -> int:
    """Write a table as CSV or Parquet (atomically); returns the number of rows."""
    if fmt not in FORMATS:
        raise FormatError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise FormatError(
                "Parquet export needs pyarrow: pip install 'armtrack[parquet]' (or use --format csv)"
            ) from None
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
    return write_table(topic_table(source, topic), fmt, output)
