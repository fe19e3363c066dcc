"""Exporting one topic as a table: the library call behind ``armtrack export``."""

from __future__ import annotations

import numpy as np

from armtrack.formats.errors import FormatError
from armtrack.formats.output import atomic_output
from armtrack.formats.mcap.reader import read_mcap

FORMATS = ("csv", "parquet")


def topic_table(source, topic: str):
    """A topic as a flat pandas DataFrame: t_ns, t_s, then one column per scalar field."""
    rec = read_mcap(source, [topic])
    df = rec.topic(topic).to_dataframe()
    t_ns = df.index.asi8
    df = df.reset_index(drop=True)
    df.insert(0, "t_s", t_ns * 1e-9)
    df.insert(0, "t_ns", t_ns)
    for key, value in rec.topic(topic).strings.items():
        if isinstance(value, np.ndarray):  # varies per message: keep it as a column
            df[key] = value
    return df


def export_topic(source, topic: str, fmt: str, output) -> int:
    """Write one topic as CSV or Parquet; returns the number of rows."""
    if fmt not in FORMATS:
        raise FormatError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    df = topic_table(source, topic)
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
