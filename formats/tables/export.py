"""Exporting one topic as a table: what ``armtrack export`` writes.

One writer, :func:`write_blocks`, takes a topic in pieces (the messages in order, any number
at a time: a chunk's worth from a file read by chunks, or slices of a topic read whole), and
writes them in blocks of about :data:`BLOCK_ROWS` rows: a Parquet row group, or that many CSV
lines, each encoded on another thread while the next is read. What is held is a block or two,
never the table.

The columns are settled by the first block, as the whole topic would settle them. A column
that holds one value there (a covariance, mostly) is written as that value: in Parquet plain and
zstd-compressed, a page of it a few bytes; in CSV as its text made once, as pandas writes it
(0.0, where pyarrow writes a column of many values' 0.0 as 0). A later block that contradicts
the first (a string field that starts to vary, which becomes a column; in CSV also another value
in such a column, whose text would then differ from the whole topic's) raises
:class:`NeedsWholeTopic`: the caller writes the topic again from its whole read, where the table
has one shape from the start. The table is thus the same, value for value (and CSV byte for
byte), whatever the blocks.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from armtrack.formats.errors import FormatError
from armtrack.formats.mcap.topic_blocks import concatenate, constant_column, rows
from armtrack.formats.output import atomic_output
from armtrack.formats.sources import read_recording

FORMATS = ("csv", "parquet")
#: the format an output's extension names
EXTENSIONS = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}
#: rows written at a time: a Parquet row group, a run of CSV lines (about 5 MB of an Imu topic's
#: varying columns; its CSV text, about 18 MB, is what a formatting thread holds)
BLOCK_ROWS = 1 << 16


class NeedsWholeTopic(Exception):
    """Pieces that cannot give the table the whole topic gives (a block that contradicts the
    first, no message at all): write it from the whole read."""


def format_for(output: str, fmt: str | None) -> str:
    """The format asked for, or the one the output's name says (csv for stdout or no extension);
    a format that contradicts the extension is refused (a .parquet file of CSV text would mislead)."""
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


def export_topic(source, topic: str, fmt: str, output) -> int:
    """Write one topic as CSV or Parquet; returns the number of rows."""
    return write_topic_table(read_recording(source, [topic]).topic(topic), fmt, output)


def write_topic_table(data, fmt: str, output) -> int:
    """Write a decoded topic (TopicData) as CSV or Parquet (atomically), in blocks of its rows;
    returns the number of rows."""
    n = len(data)
    return write_blocks((rows(data, slice(a, a + BLOCK_ROWS)) for a in range(0, max(n, 1), BLOCK_ROWS)),
                        fmt, output)


def write_blocks(pieces: Iterable, fmt: str, output) -> int:
    """Write a topic given as pieces (TopicData of the same topic, in order) as CSV or Parquet
    (atomically); returns the number of rows. Raises :class:`NeedsWholeTopic` (nothing written)
    where a block contradicts the first; an exception of ``pieces`` leaves nothing behind either.

    Parquet goes straight from the columns to pyarrow, without a DataFrame between (pandas is not
    even imported); CSV is pyarrow's writer too, or pandas' where strings vary per message (pandas
    quotes them as its readers expect).
    """
    if fmt not in FORMATS:
        raise FormatError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt == "parquet":
        _pyarrow()
    blocks = _blocks(pieces)
    first = next(blocks)
    columns = flat_columns(first)
    with atomic_output(output) as f:
        if fmt == "parquet":
            table = _ParquetTable(f, columns)
        elif _has_pyarrow() and not any(col.dtype == object for col in columns.values()):
            table = _CsvTable(f, columns)
        else:
            table = _PandasCsvTable(f, columns)
        n = _write_pipelined(table, itertools.chain([columns], (flat_columns(b) for b in blocks)))
    return n


def _blocks(pieces: Iterable) -> Iterator:
    """The pieces joined into blocks of at least BLOCK_ROWS rows (the last one shorter)."""
    held, count, given = [], 0, False
    for piece in pieces:
        held.append(piece)
        count += len(piece)
        if count >= BLOCK_ROWS:
            yield concatenate(held)
            held, count, given = [], 0, True
    if held:
        yield concatenate(held)
    elif not given:
        raise NeedsWholeTopic("no messages")  # the whole read knows the empty table's columns


def _write_pipelined(table, blocks) -> int:
    """Each block's columns prepared here, encoded on the table's threads while the next block is
    read, and put into the file in order; returns the number of rows."""
    n = 0
    pending: deque = deque()
    pool = ThreadPoolExecutor(max_workers=table.threads, thread_name_prefix="armtrack-export")
    try:
        for columns in blocks:
            prepared = table.prepare(columns)
            n += len(columns["t_ns"])
            pending.append(pool.submit(table.encode, prepared))
            while len(pending) > table.threads + 1:  # one block queued: reading goes on while they encode
                table.put(pending.popleft().result())
        while pending:
            table.put(pending.popleft().result())
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        table.discard()
        raise
    pool.shutdown()
    table.close()
    return n


class _Table:
    """A table format fed blocks: ``prepare`` (this thread) makes a block's arrays, ``encode`` (on
    one of ``threads`` workers) its bytes, ``put`` them in the file, in order."""

    threads = 1

    def put(self, encoded) -> None:
        pass

    def close(self) -> None:
        pass

    def discard(self) -> None:
        """After a failure: let go of a file that is thrown away."""


class _Shape:
    """What the first block settled: the columns' names and types, and (``one_value``) those that
    hold one value, with its bytes; :meth:`check` raises NeedsWholeTopic on a block that
    contradicts it."""

    def __init__(self, columns: dict[str, np.ndarray], one_value: bool):
        self.names = list(columns)
        self.dtypes = [col.dtype for col in columns.values()]
        self.constant = {name: col[0].tobytes() for name, col in columns.items()
                         if one_value and constant_column(col)}

    def check(self, columns: dict[str, np.ndarray]) -> None:
        if list(columns) != self.names or [c.dtype for c in columns.values()] != self.dtypes:
            raise NeedsWholeTopic("the columns changed")
        for name, value in self.constant.items():
            col = columns[name]
            if len(col) and not (constant_column(col) and col[0].tobytes() == value):
                raise NeedsWholeTopic(f"{name} no longer holds one value")


class _ParquetTable(_Table):
    """Row groups of a Parquet file. A column that holds one value in the first block is written
    plain and zstd-compressed (a page of one value is a few bytes of it): a third of the time of
    a dictionary of one entry, in pyarrow; the others as Parquet's default, snappy."""

    def __init__(self, f, columns: dict[str, np.ndarray]):
        pa, pq = _pyarrow()
        self.names = list(columns)
        self.shape = _Shape(columns, one_value=False)  # another value is written as it is
        self.values = _Repeated()
        first = self._arrays(columns)
        self.schema = pa.schema([(name, a.type) for name, a in zip(self.names, first)])
        constant = {name for name, col in columns.items() if constant_column(col)}
        # the Arrow schema is not stored: readers see the columns as plain numbers, as they were
        self.writer = pq.ParquetWriter(f, self.schema, use_dictionary=False, store_schema=False,
                                       compression={name: "zstd" if name in constant else "snappy"
                                                    for name in self.names})

    def _arrays(self, columns) -> list:
        return [self.values(col) if constant_column(col) else _arrow(col) for col in columns.values()]

    def prepare(self, columns):
        import pyarrow as pa

        self.shape.check(columns)
        return pa.Table.from_arrays(self._arrays(columns), schema=self.schema)

    def encode(self, table) -> None:
        self.writer.write_table(table, row_group_size=max(1, table.num_rows))

    def close(self) -> None:
        self.writer.close()

    def discard(self) -> None:
        # pyarrow would close it when collected, with an error on stderr once the file is gone
        with contextlib.suppress(Exception):
            self.writer.close()


class _CsvTable(_Table):
    """The CSV that pandas writes (the same header, shortest round-trip floats), by pyarrow's writer
    on two threads; a column of one value has its text made once, as pandas writes it (0.0, not 0)."""

    threads = 2

    def __init__(self, f, columns: dict[str, np.ndarray]):
        self.f = f
        self.shape = _Shape(columns, one_value=True)
        self.repeated = _RepeatedText()
        self.texts = {name: _text(col[0]) for name, col in columns.items() if name in self.shape.constant}
        f.write((",".join(_csv_field(name) for name in columns) + "\n").encode())

    def prepare(self, columns):
        import pyarrow as pa

        self.shape.check(columns)
        arrays = []
        for name, col in columns.items():
            if name in self.texts:
                arrays.append(self.repeated(self.texts[name], len(col)))
            elif constant_column(col):  # one value in this block only: its text as pyarrow writes it elsewhere
                arrays.append(self.repeated(_arrow_text(col[0]), len(col)))
            else:
                arrays.append(_arrow(col))
        return pa.Table.from_arrays(arrays, names=list(columns))

    def encode(self, table):
        import pyarrow as pa
        import pyarrow.csv as pcsv

        sink = pa.BufferOutputStream()
        pcsv.write_csv(table, sink, pcsv.WriteOptions(include_header=False, quoting_style="none"))
        return sink.getvalue()

    def put(self, text) -> None:
        self.f.write(memoryview(text))


class _PandasCsvTable(_Table):
    """CSV by pandas' writer: strings that vary per message, quoted where they need it."""

    def __init__(self, f, columns: dict[str, np.ndarray]):
        self.f = f
        self.shape = _Shape(columns, one_value=False)  # pandas writes one value as it writes many
        self.header = True

    def prepare(self, columns):
        import pandas as pd

        self.shape.check(columns)
        df = pd.DataFrame(columns)
        header, self.header = self.header, False
        return df, header

    def encode(self, prepared) -> bytes:
        df, header = prepared
        return df.to_csv(None, index=False, header=header, lineterminator="\n").encode()  # shortest round-trip floats

    def put(self, text: bytes) -> None:
        self.f.write(text)


class _RepeatedText:
    """A column of one text as a pyarrow string array, one per text shared by every column and
    block that holds it: pyarrow's CSV writer copies a string array's text three times faster
    than it looks each row up in a dictionary of one entry."""

    def __init__(self):
        self.arrays: dict[str, object] = {}

    def __call__(self, text: str, n: int):
        import pyarrow as pa

        whole = self.arrays.get(text)
        if whole is None or len(whole) < n:
            data = text.encode()
            rows = max(n, 2 * len(whole) if whole is not None else 0)
            offsets = np.arange(rows + 1, dtype=np.int64) * len(data)
            whole = self.arrays[text] = pa.Array.from_buffers(
                pa.large_string(), rows, [None, pa.py_buffer(offsets), pa.py_buffer(data * rows)])
        return whole.slice(0, n)


class _Repeated:
    """A column of one value as a pyarrow array, from one buffer per value shared by every block
    (no block makes its own copy)."""

    def __init__(self):
        self.buffers: dict[tuple, np.ndarray] = {}

    def __call__(self, col: np.ndarray):
        key = (col.dtype.str, col[0].tobytes())
        full = self.buffers.get(key)
        if full is None or len(full) < len(col):
            full = self.buffers[key] = np.full(max(len(col), 2 * len(full) if full is not None else 0), col[0])
        return _arrow(full[: len(col)])


def _arrow(col: np.ndarray):
    """A numpy column as a pyarrow array, without pandas (which pyarrow.array imports to look for
    pandas objects: a third of a second): numbers viewed as they are, booleans packed to bits."""
    import pyarrow as pa

    if col.dtype == object:
        return pa.array(col.tolist())
    col = np.ascontiguousarray(col)  # a column view, or one value broadcast, copied
    if col.dtype == np.bool_:
        bits = np.packbits(col, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), len(col), [None, pa.py_buffer(bits)])
    if not col.dtype.isnative:
        col = col.astype(col.dtype.newbyteorder("="))
    return pa.Array.from_buffers(pa.from_numpy_dtype(col.dtype), len(col), [None, pa.py_buffer(col)])


def _arrow_text(value) -> str:
    """One value's text as pyarrow's CSV writer writes it in a column of many values."""
    import pyarrow as pa
    import pyarrow.compute as pc

    return pc.cast(_arrow(np.asarray(value).reshape(1)), pa.string())[0].as_py()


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
