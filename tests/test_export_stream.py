"""export, streamed a chunk at a time, against the same export of the whole topic.

The truth here is the table of the topic read whole (the path stdin takes, which
tests/test_cli.py checks against the values written): the streamed table must hold the same
columns and values, row for row (CSV: the same bytes), in blocks of any size, and fall back to
the whole read wherever the blocks cannot give it, with today's errors.
"""

from __future__ import annotations

import os

import numpy as np
import pyarrow.parquet as pq
import pytest

from armtrack.formats.errors import FormatError
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.writer import McapWriter, WriterSettings
from armtrack.formats.sources import read_recording
from armtrack.formats.tables import export as table_export
from armtrack.pipeline.recordings import export as export_stage
from conftest import write_two_imus

N = 3000


@pytest.fixture
def counted(monkeypatch):
    """Counts the whole reads the stage makes (0: it streamed)."""
    seen = {"whole": 0}
    real = export_stage.read_recording

    def whole(*args, **kwargs):
        seen["whole"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(export_stage, "read_recording", whole)
    return seen


def _export(runner, cli, src, topic, out, *extra, stdin=None):
    args = ["export", "-" if stdin else str(src), "--topic", topic, "-o", str(out), *extra]
    r = runner.invoke(cli, args, input=stdin)
    assert r.exit_code == 0, r.output
    return r


def assert_streams_as_whole(runner, cli, monkeypatch, counted, tmp_path, src, topic, *, restarts=0):
    """Blocks of 250 rows: the tables of ``topic`` (Parquet and CSV) equal those of one block
    and those of the whole read (stdin), and only ``restarts`` runs read the topic whole."""
    whole_tables = {}
    for fmt in ("parquet", "csv"):
        monkeypatch.setattr(table_export, "BLOCK_ROWS", 10**9)
        one = tmp_path / f"one.{fmt}"
        _export(runner, cli, src, topic, one)
        piped = tmp_path / f"piped.{fmt}"
        _export(runner, cli, src, topic, piped, stdin=src.read_bytes())
        monkeypatch.setattr(table_export, "BLOCK_ROWS", 250)
        before = counted["whole"]
        small = tmp_path / f"small.{fmt}"
        r = _export(runner, cli, src, topic, small)
        assert counted["whole"] - before == restarts
        assert r.stderr == f"exported {N} rows of {topic}\n"
        if fmt == "csv":
            assert small.read_bytes() == one.read_bytes() == piped.read_bytes()
            assert small.read_bytes().count(b"\n") == N + 1
        else:
            a, b, c = (pq.read_table(p) for p in (small, one, piped))
            assert a.equals(b) and a.equals(c), topic  # names, types, every value of every row
            assert a.num_rows == N
            meta = pq.ParquetFile(small).metadata
            sizes = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
            assert len(sizes) > 5 and max(sizes) < 2 * 250  # a block and a chunk at most, never the topic
        whole_tables[fmt] = small
    return whole_tables


@pytest.fixture
def many_chunks(tmp_path):
    path = tmp_path / "many.mcap"
    write_two_imus(path, n=N, settings=WriterSettings(chunk_size=16 * 1024))
    assert len(read_mcap(path, (), keep_chunks=True).kept_chunks) > 40
    return path


@pytest.mark.parametrize("topic", ["/forearm/imu", "/upper_arm/mag"])
def test_streamed_blocks_equal_one_block(many_chunks, runner, cli, monkeypatch, counted, tmp_path, topic):
    tables = assert_streams_as_whole(runner, cli, monkeypatch, counted, tmp_path, many_chunks, topic)
    written = read_recording(many_chunks, [topic]).topic(topic)
    t = pq.read_table(tables["parquet"])
    assert np.array_equal(t["t_ns"].to_numpy(), written.t)


def _flags(path, data: np.ndarray, frame_ids=("forearm",)):
    """A BoolStamped topic of the flags ``data``, in chunks of about 70 messages; frame_id
    changing at the middle when two are given."""
    t = 1_000_000_000 + np.arange(N, dtype=np.int64) * 5_000_000
    with open(path, "wb") as f:
        w = McapWriter(f, WriterSettings(chunk_size=4 * 1024))
        for rows, frame_id in zip(np.array_split(np.arange(N), len(frame_ids)), frame_ids):
            w.write_topic("/forearm/imu/saturated", "armtrack_msgs/msg/BoolStamped",
                          {"t": t[rows], "data": data[rows]}, frame_id=frame_id)
        w.finish()
    return path


def _random_flags(first_false: int, quiet=slice(0, 0)) -> np.ndarray:
    data = np.random.default_rng(3).random(N) < 0.3
    data[:first_false] = False
    data[quiet] = False
    return data


def test_a_column_of_one_value_in_some_blocks_only(tmp_path, runner, cli, monkeypatch, counted):
    """Flags that vary from the first block on, and are all False for 1000 rows later (blocks of
    one value): streamed, their text as in a column of many values (false, not False)."""
    src = _flags(tmp_path / "flags.mcap", _random_flags(100, quiet=slice(1000, 2000)))
    texts = []
    real = table_export._arrow_text
    monkeypatch.setattr(table_export, "_arrow_text", lambda v: texts.append(real(v)) or texts[-1])
    tables = assert_streams_as_whole(runner, cli, monkeypatch, counted, tmp_path, src, "/forearm/imu/saturated")
    assert texts and set(texts) == {"false"}  # some blocks held one value
    text = tables["csv"].read_text()
    assert "False" not in text and text.count(",false\n") > 1000


def test_a_column_that_starts_to_vary_after_the_first_block(tmp_path, runner, cli, monkeypatch, counted):
    """One value through the first block, then others: the CSV is written again from the whole
    topic (as pandas writes it there), Parquet streams on."""
    src = _flags(tmp_path / "flags.mcap", _random_flags(1500))
    monkeypatch.setattr(table_export, "BLOCK_ROWS", 250)
    for fmt, restarts in (("parquet", 0), ("csv", 1)):
        before = counted["whole"]
        _export(runner, cli, src, "/forearm/imu/saturated", tmp_path / f"small.{fmt}")
        assert counted["whole"] - before == restarts
        _export(runner, cli, src, "/forearm/imu/saturated", tmp_path / f"piped.{fmt}", stdin=src.read_bytes())
    assert (tmp_path / "small.csv").read_bytes() == (tmp_path / "piped.csv").read_bytes()
    assert pq.read_table(tmp_path / "small.parquet").equals(pq.read_table(tmp_path / "piped.parquet"))


def test_a_string_that_changes_on_the_way(tmp_path, runner, cli, monkeypatch, counted):
    """frame_id one value through the first half, another after: a column of the table, which the
    whole read writes (the first blocks could not have had it)."""
    src = _flags(tmp_path / "frames.mcap", _random_flags(100), frame_ids=("a", "b"))
    tables = assert_streams_as_whole(runner, cli, monkeypatch, counted, tmp_path, src, "/forearm/imu/saturated",
                                     restarts=1)
    assert pq.read_table(tables["parquet"])["frame_id"].to_pylist() == ["a"] * (N // 2) + ["b"] * (N // 2)


def _reordered(src, dst, order, chunk_size=16 * 1024):
    """``src``'s /forearm/imu rewritten by the mcap library with its messages in ``order``. The
    library puts the schemas and channels into the first chunk: a chunk of another topic's."""
    from mcap.writer import Writer

    rec = read_mcap(src, (), raw=True)
    block, ch = rec.raw["/forearm/imu"], rec.channels["/forearm/imu"]
    with open(dst, "wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        w.start("ros2", "test")
        sid = w.register_schema(ch.schema.name, ch.schema.encoding, ch.schema.data)
        cid = w.register_channel("/forearm/imu", "cdr", sid)
        other = w.register_channel("/other", "cdr", sid)
        w.add_message(other, log_time=0, data=block.payload(0), publish_time=0)
        w.flush()
        for i in order:
            w.add_message(cid, log_time=int(block.log_time[i]), data=block.payload(i),
                          publish_time=int(block.log_time[i]), sequence=int(i))
        w.finish()
    return dst


@pytest.mark.parametrize("kind", ["chunks swapped", "chunks overlapping", "shuffled within chunks"])
def test_messages_out_of_order_come_out_in_time_order(many_chunks, tmp_path, runner, cli, monkeypatch, counted,
                                                      kind):
    rng = np.random.default_rng(5)
    order = {
        "chunks swapped": np.r_[np.arange(N // 2, N), np.arange(N // 2)],
        "chunks overlapping": np.r_[np.arange(0, N, 2), np.arange(1, N, 2)],
        "shuffled within chunks": np.concatenate([rng.permutation(part) for part in np.array_split(np.arange(N), 60)]),
    }[kind]
    src = _reordered(many_chunks, tmp_path / "disorder.mcap", order)
    tables = assert_streams_as_whole(runner, cli, monkeypatch, counted, tmp_path, src, "/forearm/imu")
    got = pq.read_table(tables["parquet"])
    expected = read_recording(many_chunks, ["/forearm/imu"]).topic("/forearm/imu")
    assert np.array_equal(got["t_ns"].to_numpy(), expected.t)  # the original order again
    assert np.array_equal(got["angular_velocity.y"].to_numpy(), expected["angular_velocity"][:, 1])


def _whole_error(path, topic) -> str:
    """The Error line the whole read gives (today's path)."""
    with pytest.raises(FormatError) as e:
        read_recording(path, [topic])
    return f"Error: {e.value}"


def _fails_as_whole(runner, cli, bad, topic, tmp_path, fragment):
    expected = _whole_error(bad, topic)
    assert fragment in expected
    for name in ("o.csv", "o.parquet"):
        before = set(os.listdir(tmp_path))
        r = runner.invoke(cli, ["export", str(bad), "--topic", topic, "-o", str(tmp_path / name)])
        assert r.exit_code == 1 and r.stdout == ""
        assert r.stderr == expected + "\n"
        assert set(os.listdir(tmp_path)) == before  # no output, no temporary


def test_a_corrupt_chunk_of_the_topic(many_chunks, tmp_path, runner, cli, monkeypatch):
    """A chunk in the middle of the topic fails its check: the blocks before it were written, and
    are thrown away; the error is the whole read's."""
    from mcap.reader import make_reader

    monkeypatch.setattr(table_export, "BLOCK_ROWS", 250)
    with open(many_chunks, "rb") as f:
        summary = make_reader(f).get_summary()
    cid = next(c.id for c in summary.channels.values() if c.topic == "/forearm/imu")
    chunks = [c for c in summary.chunk_indexes if cid in c.message_index_offsets]
    chunk = chunks[len(chunks) * 2 // 3]
    data = bytearray(many_chunks.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    given = []
    real = export_stage.topic_pieces
    monkeypatch.setattr(export_stage, "topic_pieces", lambda *a: (given.append(len(p)) or p for p in real(*a)))
    _fails_as_whole(runner, cli, bad, "/forearm/imu", tmp_path, f"the chunk at byte {chunk.chunk_start_offset}")
    assert sum(given) > 4 * 250  # blocks were written before the damage was met


def test_a_truncated_file_and_a_missing_topic(many_chunks, tmp_path, runner, cli):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(many_chunks.read_bytes()[: many_chunks.stat().st_size // 2])
    _fails_as_whole(runner, cli, cut, "/forearm/imu", tmp_path, f"armtrack recover {cut} -o FIXED.mcap")
    _fails_as_whole(runner, cli, many_chunks, "/elbow/imu", tmp_path, "has no topic /elbow/imu (it has: ")


def test_a_topic_without_messages(tmp_path, runner, cli, counted):
    """A channel with no message: the whole read's empty table (its three time columns)."""
    from mcap.writer import Writer

    src = tmp_path / "empty.mcap"
    with open(src, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        w.register_channel("/forearm/imu", "cdr", w.register_schema("sensor_msgs/msg/Imu", "ros2msg", b""))
        w.finish()
    r = _export(runner, cli, src, "/forearm/imu", tmp_path / "e.csv")
    assert r.stderr == "exported 0 rows of /forearm/imu\n"
    assert (tmp_path / "e.csv").read_text() == "t_ns,t_s,log_time_ns\n"
    assert counted["whole"] == 1
