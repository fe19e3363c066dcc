"""report and evaluate, streamed: many blocks, few blocks, a chunk out of time order and the
recording read whole (stdin) give the same figures; bad input keeps its Error lines."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from armtrack.formats.mcap.blocks import MessageBlock
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.writer import McapWriter, WriterSettings
from armtrack.pipeline.engine.source import open_indexed, open_whole
from armtrack.pipeline.report.data import _read, _report_data, read_report_data
from conftest import rechunk, simulate_to

TOL = 1e-9


def _run(*args, stdin=None) -> subprocess.CompletedProcess:
    return subprocess.run(["armtrack", *map(str, args)], capture_output=True, stdin=stdin)


def _sub(block: MessageBlock, a: int, b: int) -> MessageBlock:
    return MessageBlock(block.data, block.offsets[a:b], block.lengths[a:b], block.log_time[a:b],
                        block.publish_time[a:b], block.sequence[a:b])


def _late_chunk(src, dst):
    """The recording in three flushes: each topic's first 30 %, the next 50 %, then the rest
    together with the whole of /upper_arm/mag, in one chunk that spans the recording and so
    is read second (as a fuse output's last chunk is)."""
    rec = read_mcap(src, (), raw=True)
    with open(dst, "wb") as f:
        w = McapWriter(f, WriterSettings(chunk_size=256 * 1024 * 1024))
        ids = {t: w.add_channel(t, ch.schema.name if ch.schema else "", ch.schema.encoding if ch.schema else "",
                                ch.schema.data if ch.schema else b"", ch.message_encoding, ch.metadata)
               for t, ch in rec.channels.items()}
        whole = "/upper_arm/mag"
        for lo, hi in ((0.0, 0.3), (0.3, 0.8), (0.8, 1.0)):
            for topic, block in rec.raw.items():
                n = len(block)
                if topic == whole:
                    if hi == 1.0:
                        w.write_block(ids[topic], block)
                    continue
                w.write_block(ids[topic], _sub(block, int(lo * n), int(hi * n)))
            w.flush()
        for name, values in rec.metadata:
            w.add_metadata(name, values)
        for a in rec.attachments:
            w.add_attachment(a.name, a.data, a.media_type, a.log_time, a.create_time)
        w.finish()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    sim, cal = simulate_to(d, "--motion", "fast", "--duration", "20", "--seed", "5")
    for args in (("fuse", sim, "--cal", cal, "-q", "-o", d / "fused.mcap"),
                 ("kinematics", d / "fused.mcap", "--elbow-constraint", "-q", "-o", d / "kin.mcap")):
        r = _run(*args)
        assert r.returncode == 0, r.stderr
    rechunk(d / "kin.mcap", d / "many.mcap", 16 * 1024)
    rechunk(d / "kin.mcap", d / "few.mcap", 256 * 1024 * 1024)
    _late_chunk(d / "kin.mcap", d / "late.mcap")
    return d


def _steps(path) -> int:
    src = open_indexed(path, required=False)
    return sum(1 for _ in src.steps(["/upper_arm/orientation", "/upper_arm/fusion", "/arm/wrist"]))


def test_the_files_stream_as_meant(files):
    assert _steps(files / "many.mcap") > 30 and _steps(files / "few.mcap") == 1
    src = open_indexed(files / "late.mcap", required=False)
    firsts = [int(s.pieces["/upper_arm/orientation"].t[0]) for s in src.steps(["/upper_arm/orientation"])
              if "/upper_arm/orientation" in s.pieces and len(s.pieces["/upper_arm/orientation"])]
    assert len(firsts) == 3 and firsts[1] > firsts[2]  # the last samples come before the middle ones


def _largest_difference(a, b, path="") -> float:
    """The largest difference of two JSON-like trees of the same shape (keys, strings, NaN alike)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        return max([_largest_difference(a[k], b[k], f"{path}/{k}") for k in a], default=0.0)
    if isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        return max([_largest_difference(x, y, path) for x, y in zip(a, b)], default=0.0)
    if isinstance(a, float):
        assert math.isnan(a) == math.isnan(b), path
        return 0.0 if math.isnan(a) else abs(a - b) / max(1.0, abs(a))
    assert a == b, path
    return 0.0


def _evaluate(*args, stdin=None) -> dict:
    r = _run("evaluate", *args, "--json", stdin=stdin)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_evaluate_the_same_in_any_blocks_and_whole(files):
    many = _evaluate(files / "many.mcap")
    with open(files / "kin.mcap", "rb") as f:
        whole = _evaluate("-", stdin=f)
    assert set(many["joints"]) >= {"elbow_flexion", "forearm_pronation"}
    assert {"/forearm/orientation", "/forearm/orientation/constrained"} <= set(many["relative_orientation"])
    assert many["/forearm/orientation"]["n_samples"] == 2000
    for other in (_evaluate(files / "few.mcap"), _evaluate(files / "late.mcap"), whole):
        assert _largest_difference(many, other) < TOL


def _arrays(data) -> dict:
    """The report's figure data and summary as one tree (arrays as lists)."""
    def plain(v):
        if isinstance(v, np.ndarray):
            return plain(v.tolist())
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, list):
            return [plain(x) for x in v]
        return v
    summary = dict(data.summary)
    summary.pop("source")
    series = {seg: {k: v for k, v in vars(s).items()} for seg, s in data.segments.items()}
    return plain({"summary": summary, "series": series, "arm": data.arm, "raw": data.raw})


@pytest.mark.slow  # several whole reports, and CLI runs
def test_report_summary_and_figures_the_same_in_any_blocks_and_whole(files):
    many = _arrays(read_report_data(files / "many.mcap"))
    whole = _arrays(_report_data(open_whole(files / "kin.mcap", _read, required=False)))
    assert len(many["series"]["forearm"]["t_s"]) == 2000 and len(many["arm"]["t_s"]) == 2000
    assert len(many["raw"]["forearm"]["gyro"]) == 2000  # calibration.json attached: the raw IMU drawn
    for other in (_arrays(read_report_data(files / "few.mcap")), _arrays(read_report_data(files / "late.mcap")), whole):
        assert _largest_difference(many, other) < TOL
    with open(files / "kin.mcap", "rb") as f:
        r = _run("report", "-", "-q", "-o", files / "rep_stdin", stdin=f)
    assert r.returncode == 0, r.stderr
    r = _run("report", files / "many.mcap", "-q", "-o", files / "rep_many")
    assert r.returncode == 0, r.stderr
    a, b = (json.loads((files / name / "summary.json").read_text()) for name in ("rep_stdin", "rep_many"))
    a.pop("source"), b.pop("source")
    assert _largest_difference(a, b) < TOL


def test_figures_keep_their_size_at_any_length():
    from armtrack.pipeline.report.data import MAX_POINTS, thinned

    for n in (10, MAX_POINTS, 2 * MAX_POINTS - 1, 2 * MAX_POINTS, 720_000, 7_200_000):
        k = thinned(n)
        assert k[0] == 0 and np.all(np.diff(k) == max(1, n // MAX_POINTS))
        assert min(n, MAX_POINTS) <= len(k) < 2 * MAX_POINTS


@pytest.mark.slow  # several whole reports, and CLI runs
def test_bad_input_keeps_its_errors_and_leaves_nothing(files, tmp_path):
    r = _run("report", files / "sim.mcap", "-o", tmp_path / "rep")
    assert r.returncode == 1 and r.stderr.decode().strip() == (
        f"Error: {files / 'sim.mcap'} has no /<segment>/fusion topic: run armtrack fuse on it first (the report "
        f"reads a fused or kinematics file)")
    r = _run("evaluate", files / "sim.mcap", "-o", tmp_path / "ev.json")
    assert r.returncode == 1 and r.stderr.decode().strip() == (
        f"Error: {files / 'sim.mcap'} has no orientation topic with a /truth/<segment>/orientation twin; run "
        f"armtrack fuse on a file with reference data first")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((files / "many.mcap").read_bytes()[:100_000])
    for args in (("report", cut, "-o", tmp_path / "rep"), ("evaluate", cut, "-o", tmp_path / "ev.json")):
        r = _run(*args)
        line = r.stderr.decode().strip()
        assert r.returncode == 1 and line.startswith("Error: ") and "\n" not in line and "internal error" not in line
    # a chunk the report reads, damaged: the reader's line, as when the file was read whole
    src = open_indexed(files / "many.mcap", required=False)
    fusion = src.rec.channels["/upper_arm/fusion"].id
    chunk = [c for c in src.rec.kept_chunks if fusion in c.ref.index_offsets][3].ref
    data = bytearray((files / "many.mcap").read_bytes())
    data[chunk.start + chunk.length // 2:chunk.start + chunk.length // 2 + 64] = bytes(64)
    (tmp_path / "damaged.mcap").write_bytes(data)
    r = _run("report", tmp_path / "damaged.mcap", "-o", tmp_path / "rep")
    assert r.returncode == 1 and r.stderr.decode().strip() == (
        f"Error: {tmp_path / 'damaged.mcap'}: the chunk at byte {chunk.start} does not decompress "
        f"(LZ4F_decompress failed with code: ERROR_decompressionFailed)")
    # estimates but no truth: nothing to evaluate; the report is made without the errors
    rec = read_mcap(files / "kin.mcap", (), raw=True)
    truthless = [t for t in rec.channels if t.startswith("/truth/")]
    with open(tmp_path / "no_truth.mcap", "wb") as f:
        w = McapWriter(f)
        w.copy_recording(rec, skip_topics=truthless)
        w.finish()
    r = _run("evaluate", tmp_path / "no_truth.mcap", "-o", tmp_path / "ev.json")
    assert r.returncode == 1 and r.stderr.decode().strip() == (
        f"Error: {tmp_path / 'no_truth.mcap'} has no orientation topic with a /truth/<segment>/orientation twin; "
        f"run armtrack fuse on a file with reference data first")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap", "damaged.mcap", "no_truth.mcap"]
    r = _run("report", tmp_path / "no_truth.mcap", "-q", "-o", tmp_path / "rep")
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert r.returncode == 0 and "positions" not in summary
    assert "orientation_compensated_rmse_deg" not in summary["segments"]["forearm"]


def test_a_stamp_out_of_order_is_an_error(tmp_path):
    from armtrack.errors import ArmtrackError
    from armtrack.formats.mcap.topic_data import TopicData
    from armtrack.pipeline.engine.joined import Follow, Joined

    def piece(t):
        t = np.asarray(t, np.int64)
        return TopicData("/a", "geometry_msgs/msg/QuaternionStamped", t, {"t": t, "quaternion": np.tile([1.0, 0, 0, 0], (len(t), 1))}, {})

    j = Joined("/a", ("quaternion",), {"b": Follow("/b", "quaternion", "slerp")})
    with pytest.raises(ArmtrackError, match=r"/b holds the stamp 0.000000002 s twice or out of order"):
        j.push({"/a": piece([1, 2, 3]), "/b": piece([1, 2, 2, 3])}, {"/a": 10, "/b": 10})


def test_the_report_reads_only_the_topics_it_shows(files, monkeypatch):
    from armtrack.pipeline.engine.source import IndexedSource

    read: list[str] = []
    steps = IndexedSource.steps

    def spy(self, topics, fields=None, pick=None):
        read.extend(topics)
        return steps(self, topics, fields, pick)

    monkeypatch.setattr(IndexedSource, "steps", spy)
    data = read_report_data(files / "many.mcap")
    names = open_indexed(files / "many.mcap", required=False).names()
    assert "/forearm/orientation/constrained" in names and "/forearm/orientation/constrained" not in read
    assert {"/forearm/orientation", "/truth/forearm/orientation", "/arm/joint_angles"} <= set(read)
    assert not any(t.startswith(("/tf", "/arm/markers", "/arm/body")) for t in read)
    assert "orientation_compensated_rmse_deg" in data.summary["segments"]["forearm"]
