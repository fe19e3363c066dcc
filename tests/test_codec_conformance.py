"""Conformance of armtrack's MCAP / ROS 2 CDR codecs with the reference implementation.

The reference is the mcap library (``mcap.reader.make_reader``, ``mcap.writer.Writer``) and
mcap-ros2-support (``generate_dynamic`` / ``serialize_dynamic``, ``DecoderFactory``,
``mcap_ros2.writer.Writer``). Every type armtrack writes at the top level is checked in both
directions, field by field and bit for bit:

1. our fast path (``Layout.encode`` / ``McapWriter.write_topic``) -> the reference decoder;
2. the reference serializer -> our fast path (``Layout.decode`` / ``read_mcap``);
3. files written by ``McapWriter`` -> the mcap library's CRC-validating, index-using reader.

Every random generator is seeded; sizes are small but chunks are made small too, so that
messages of one topic spread over many chunks.
"""

from __future__ import annotations

import io
import json
import re
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Chunk, DataEnd, MessageIndex, Schema as McapSchema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapRawWriter
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer

from armtrack.formats.mcap.blocks import MessageBlock
from armtrack.formats.mcap.cdr import compile_layout, decode_message, encode_message, template_of
from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.schemas import DEFINITIONS, message_defs, schema_text
from armtrack.formats.mcap.writer import McapWriter, WriterSettings
from conftest import NonSeekable

NS = 1_000_000_000
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}

# --- the types under test ----------------------------------------------------------------------
#
# A case lists every numeric column of a type (name, kind, message path, element count) and
# every string (TopicData.strings key -> message path, value). Kinds: ``time`` (int64 ns <->
# sec/nanosec), ``vec`` ((n, 3) <-> x, y, z), ``quat`` ((n, 4) w, x, y, z <-> wire x, y, z, w),
# ``f64`` (scalar or (n, k)), ``u8``, ``u32``, ``bool``.

DTYPES = {"time": np.int64, "vec": np.float64, "quat": np.float64, "f64": np.float64, "f32": np.float32,
          "u8": np.uint8, "u32": np.uint32, "bool": np.bool_}


@dataclass
class Case:
    type_name: str
    topic: str
    fields: list  # (column, kind, path, k or None)
    strings: dict  # strings key -> (path, value)
    counts: dict = field(default_factory=dict)  # sequence counts of the template

    @property
    def id(self) -> str:
        return self.type_name.split("/")[-1]

    def template(self) -> dict:
        tmpl = {path: value for path, value in self.strings.values()}
        tmpl.update(self.counts)
        return tmpl

    def layout(self):
        return compile_layout(message_defs(self.type_name), self.type_name, self.template())

    def writer_strings(self) -> tuple[str, dict]:
        """(frame_id, strings) as McapWriter.write_topic takes them."""
        frame_id = ""
        others = {}
        for path, value in self.strings.values():
            if path == "header.frame_id":
                frame_id = value
            else:
                others[path] = value
        return frame_id, others


def _header(frame_id):
    return [("t", "time", "header.stamp", None)], {"frame_id": ("header.frame_id", frame_id)}


def _stamped(type_name, topic, frame_id, body):
    f, s = _header(frame_id)
    return Case(type_name, topic, f + body, s)


JOINTS = ["shoulder_plane", "shoulder_elevation", "shoulder_rotation", "elbow_flexion", "pronation"]
TF_CHAIN = [("world", "shoulder"), ("shoulder", "upper_arm"), ("upper_arm", "forearm"),
            ("forearm", "hand")]


def _tf_case() -> Case:
    fields, strings = [], {}
    for i, (parent, child) in enumerate(TF_CHAIN):
        p = f"transforms[{i}]"
        fields += [
            (f"{p}.header.stamp", "time", f"{p}.header.stamp", None),
            (f"{p}.transform.translation", "vec", f"{p}.transform.translation", None),
            (f"{p}.transform.rotation", "quat", f"{p}.transform.rotation", None),
        ]
        strings[f"{p}.header.frame_id"] = (f"{p}.header.frame_id", parent)
        strings[f"{p}.child_frame_id"] = (f"{p}.child_frame_id", child)
    return Case("tf2_msgs/msg/TFMessage", "/tf", fields, strings, {"transforms": len(TF_CHAIN)})


def make_cases() -> list[Case]:
    cov = lambda name: (name, "f64", name, 9)  # noqa: E731
    return [
        _stamped("sensor_msgs/msg/Imu", "/upper_arm/imu", "upper_arm_imu", [
            ("orientation", "quat", "orientation", None), cov("orientation_covariance"),
            ("angular_velocity", "vec", "angular_velocity", None), cov("angular_velocity_covariance"),
            ("linear_acceleration", "vec", "linear_acceleration", None),
            cov("linear_acceleration_covariance"),
        ]),
        _stamped("sensor_msgs/msg/MagneticField", "/forearm/mag", "forearm_imu", [
            ("magnetic_field", "vec", "magnetic_field", None), cov("magnetic_field_covariance"),
        ]),
        _stamped("geometry_msgs/msg/QuaternionStamped", "/upper_arm/orientation", "world", [
            ("quaternion", "quat", "quaternion", None),
        ]),
        _stamped("geometry_msgs/msg/PointStamped", "/arm/elbow", "world", [
            ("point", "vec", "point", None),
        ]),
        _stamped("geometry_msgs/msg/Vector3Stamped", "/forearm/bias", "", [
            ("vector", "vec", "vector", None),
        ]),
        Case(
            "sensor_msgs/msg/JointState", "/arm/joint_angles",
            [("t", "time", "header.stamp", None), ("position", "f64", "position", len(JOINTS)),
             ("velocity", "f64", "velocity", len(JOINTS)), ("effort", "f64", "effort", 0)],
            {"frame_id": ("header.frame_id", "arm"), "name": ("name", list(JOINTS))},
            {"position": len(JOINTS), "velocity": len(JOINTS), "effort": 0},
        ),
        _tf_case(),
        Case(
            "rcl_interfaces/msg/Log", "/armtrack/log",
            [("t", "time", "stamp", None), ("level", "u8", "level", None),
             ("line", "u32", "line", None)],
            {"name": ("name", "armtrack.fuse"), "msg": ("msg", "gap of 3 samples"),
             "file": ("file", "fuse.py"), "function": ("function", "run")},
        ),
        # references that motion capture publishes (armtrack evaluate --truth)
        _stamped("geometry_msgs/msg/PoseStamped", "/mocap/imu_pose", "mocap", [
            ("pose.position", "vec", "pose.position", None), ("pose.orientation", "quat", "pose.orientation", None),
        ]),
        _stamped("geometry_msgs/msg/PoseWithCovarianceStamped", "/mocap/pose_cov", "mocap", [
            ("pose.pose.position", "vec", "pose.pose.position", None),
            ("pose.pose.orientation", "quat", "pose.pose.orientation", None),
            ("pose.covariance", "f64", "pose.covariance", 36),
        ]),
        Case(
            "nav_msgs/msg/Odometry", "/odom",
            [("t", "time", "header.stamp", None),
             ("pose.pose.position", "vec", "pose.pose.position", None),
             ("pose.pose.orientation", "quat", "pose.pose.orientation", None),
             ("pose.covariance", "f64", "pose.covariance", 36),
             ("twist.twist.linear", "vec", "twist.twist.linear", None),
             ("twist.twist.angular", "vec", "twist.twist.angular", None),
             ("twist.covariance", "f64", "twist.covariance", 36)],
            {"frame_id": ("header.frame_id", "odom"), "child_frame_id": ("child_frame_id", "imu_body")},
        ),
        _stamped("armtrack_msgs/msg/BoolStamped", "/truth/moving", "b", [
            ("data", "bool", "data", None),
        ]),
        _stamped("armtrack_msgs/msg/Fusion", "/upper_arm/fusion", "upper_arm", [
            ("epsilon_raw", "f32", "epsilon_raw", None),
            ("epsilon_compensated", "f32", "epsilon_compensated", None),
            ("gyro_bias", "f32", "gyro_bias", 3), ("innovation", "f32", "innovation", 3),
            ("nis", "f32", "nis", None), ("flags", "u8", "flags", None),
            ("specific_force_compensated", "f32", "specific_force_compensated", 3),
        ]),
    ]


CASES = make_cases()
CASE_IDS = [c.id for c in CASES]
DEPENDENCY_ONLY = {
    "builtin_interfaces/msg/Time", "std_msgs/msg/Header", "geometry_msgs/msg/Vector3",
    "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion", "geometry_msgs/msg/Transform",
    "geometry_msgs/msg/TransformStamped", "builtin_interfaces/msg/Duration", "geometry_msgs/msg/Pose",
    "std_msgs/msg/ColorRGBA", "sensor_msgs/msg/CompressedImage", "visualization_msgs/msg/UVCoordinate",
    "visualization_msgs/msg/MeshFile", "geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistWithCovariance",
}
#: top-level types checked against the reference decoder elsewhere, with the columns armtrack writes
CHECKED_ELSEWHERE = {"visualization_msgs/msg/Marker"}  # tests/test_kinematics.py, /arm/markers

# --- seeded data -------------------------------------------------------------------------------

SPECIAL_BITS = np.array([
    0x0000000000000000, 0x8000000000000000,  # +0, -0
    0x7FF0000000000000, 0xFFF0000000000000,  # +inf, -inf
    0x7FF8000000000000, 0xFFF8000000000000,  # quiet NaN, negative NaN
    0x7FF80000DEADBEEF, 0x7FF0000000000001,  # NaN with payload, signalling NaN
    0x0000000000000001, 0x000FFFFFFFFFFFFF,  # smallest and largest subnormal
    0x7FEFFFFFFFFFFFFF, 0x3FF0000000000001,  # largest double, 1 + ulp
], np.uint64)


def _floats(rng, shape) -> np.ndarray:
    a = rng.standard_normal(shape) * 10.0 ** rng.integers(-8, 9, shape)
    flat = a.reshape(-1)
    if flat.size:
        pos = rng.choice(flat.size, min(flat.size, 3 * len(SPECIAL_BITS)), replace=False)
        flat[pos] = np.resize(SPECIAL_BITS, len(pos)).view(np.float64)
    return a


def _stamps(rng, n) -> np.ndarray:
    sec = rng.integers(0, 2**31, n, dtype=np.int64)
    ns = rng.integers(0, NS, n, dtype=np.int64)
    edges = [(0, 0), (0, NS - 1), (2**31 - 1, NS - 1), (1, NS - 1), (1_700_000_000, NS - 2),
             (2**31 - 1, 0), (1, 1)]
    for i, (s, x) in enumerate(edges[:n]):
        sec[i], ns[i] = s, x
    return sec * NS + ns


def make_columns(case: Case, n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    cols = {}
    for name, kind, _, k in case.fields:
        if kind == "time":
            cols[name] = _stamps(rng, n)
        elif kind == "vec":
            cols[name] = _floats(rng, (n, 3))
        elif kind == "quat":
            cols[name] = _floats(rng, (n, 4))
        elif kind == "f64":
            cols[name] = _floats(rng, (n,) if k is None else (n, k))
        elif kind == "f32":
            with np.errstate(over="ignore", invalid="ignore"):
                cols[name] = _floats(rng, (n,) if k is None else (n, k)).astype(np.float32)
        elif kind == "u8":
            cols[name] = rng.integers(0, 256, n).astype(np.uint8)
        elif kind == "u32":
            cols[name] = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)
            cols[name][:2] = [0, 2**32 - 1]
        elif kind == "bool":
            cols[name] = rng.random(n) < 0.5
        else:
            raise AssertionError(kind)
    return cols


def increasing_log_times(n: int, seed: int, residue: int = 0, step: int = 64) -> np.ndarray:
    """Strictly increasing log times, all congruent to ``residue`` mod ``step``."""
    rng = np.random.default_rng(seed)
    gaps = rng.integers(1, 50, n, dtype=np.int64)
    return 1_600_000_000 * NS + np.cumsum(gaps) * step + residue


# --- paths into nested messages (reference objects or our dicts) --------------------------------

_PART = re.compile(r"^(\w+)(?:\[(\d+)\])?$")


def get_path(obj, path: str):
    for part in path.split("."):
        name, idx = _PART.match(part).groups()
        obj = obj[name] if isinstance(obj, dict) else getattr(obj, name)
        if idx is not None:
            obj = obj[int(idx)]
    return obj


def set_path(d: dict, path: str, value) -> None:
    parts = path.split(".")
    cur = d
    for j, part in enumerate(parts):
        name, idx = _PART.match(part).groups()
        last = j == len(parts) - 1
        if idx is None:
            if last:
                cur[name] = value
            else:
                cur = cur.setdefault(name, {})
        else:
            items = cur.setdefault(name, [])
            i = int(idx)
            while len(items) <= i:
                items.append({})
            if last:
                items[i] = value
            else:
                cur = items[i]


def ref_dict(case: Case, cols: dict, i: int, strings: dict | None = None) -> dict:
    """Row i of our columns as the nested dict the reference serializer takes."""
    d: dict = {}
    for name, kind, path, k in case.fields:
        v = cols[name][i]
        if kind == "time":
            sec, ns = divmod(int(v), NS)
            set_path(d, path, {"sec": sec, "nanosec": ns})
        elif kind == "vec":
            set_path(d, path, {c: float(x) for c, x in zip("xyz", v)})
        elif kind == "quat":  # ours is scalar first
            set_path(d, path, {"w": float(v[0]), "x": float(v[1]), "y": float(v[2]), "z": float(v[3])})
        elif kind in ("f64", "f32"):
            set_path(d, path, float(v) if k is None else [float(x) for x in v])
        elif kind in ("u8", "u32"):
            set_path(d, path, int(v))
        elif kind == "bool":
            set_path(d, path, bool(v))
    for key, (path, value) in (strings or case.strings).items():
        set_path(d, path, value)
    return d


def assert_bits(got, ours, what="") -> None:
    a = np.atleast_1d(np.asarray(got, np.float64))
    b = np.atleast_1d(np.asarray(ours, np.float64))
    assert a.shape == b.shape, what
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), (
        f"{what}: {a.view(np.uint64)} != {b.view(np.uint64)}")


def check_message(case: Case, msg, cols: dict, i: int, strings: dict | None = None) -> None:
    """A decoded message (reference object or our nested dict) equals row i, exactly."""
    for name, kind, path, k in case.fields:
        ours = cols[name][i]
        what = f"{case.id} row {i} {name}"
        if kind == "time":
            sec, ns = get_path(msg, path + ".sec"), get_path(msg, path + ".nanosec")
            assert (int(sec), int(ns)) == divmod(int(ours), NS), what
        elif kind == "vec":
            assert_bits([get_path(msg, f"{path}.{c}") for c in "xyz"], ours, what)
        elif kind == "quat":
            assert_bits([get_path(msg, f"{path}.{c}") for c in "wxyz"], ours, what)
        elif kind in ("f64", "f32"):
            got = get_path(msg, path)
            if k is not None:
                assert len(got) == k, what
            assert_bits(got, np.asarray(ours, np.float64), what)
        elif kind in ("u8", "u32"):
            assert int(get_path(msg, path)) == int(ours), what
        elif kind == "bool":
            got = get_path(msg, path)
            assert isinstance(got, (bool, np.bool_)) and bool(got) == bool(ours), what
    for key, (path, value) in (strings or case.strings).items():
        got = get_path(msg, path)
        assert (list(got) if isinstance(value, list) else got) == value, f"{case.id} {key}"


def assert_columns_equal(got: dict, want: dict, what="") -> None:
    assert set(got) == set(want), what
    for name, w in want.items():
        g = got[name]
        assert g.dtype == w.dtype and g.shape == w.shape, f"{what} {name}: {g.dtype}{g.shape}"
        assert np.ascontiguousarray(g).tobytes() == np.ascontiguousarray(w).tobytes(), f"{what} {name}"


_REF_CACHE: dict = {}


def reference(type_name: str):
    """(decode, serialize) of the reference implementation for one of our schemas."""
    if type_name not in _REF_CACHE:
        text = schema_text(type_name)
        _REF_CACHE[type_name] = (generate_dynamic(type_name, text)[type_name],
                                 serialize_dynamic(type_name, text)[type_name])
    return _REF_CACHE[type_name]


def reference_reader(buf: bytes):
    return make_reader(io.BytesIO(buf), validate_crcs=True, decoder_factories=[DecoderFactory()])


def write_file(settings: WriterSettings, fill) -> bytes:
    out = io.BytesIO()
    w = McapWriter(out, settings)
    fill(w)
    w.finish()
    return out.getvalue()


def write_case(w: McapWriter, case: Case, cols: dict, log_time=None) -> None:
    frame_id, strings = case.writer_strings()
    w.write_topic(case.topic, case.type_name, cols, frame_id=frame_id, strings=strings,
                  log_time=log_time)


def write_reference_file(topics, compression="zstd", chunk_size=4096) -> bytes:
    """A file from the mcap library's own writer: topics = [(topic, type, payloads, log_time)]."""
    out = io.BytesIO()
    w = McapRawWriter(out, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
    w.start(profile="ros2", library="reference")
    for topic, type_name, payloads, log_time in topics:
        sid = w.register_schema(type_name, "ros2msg", schema_text(type_name).encode())
        cid = w.register_channel(topic, "cdr", sid)
        for seq, (p, t) in enumerate(zip(payloads, log_time)):
            w.add_message(cid, int(t), p, int(t) + 7, sequence=seq)
    w.finish()
    return out.getvalue()


# --- coverage of the schema table ------------------------------------------------------------


def test_cases_cover_every_top_level_type():
    assert {c.type_name for c in CASES} == set(DEFINITIONS) - DEPENDENCY_ONLY - CHECKED_ELSEWHERE


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_layout_has_exactly_the_case_columns(case):
    """The case names every column and string of the layout, so no field goes unchecked."""
    layout = case.layout()
    assert [c.name for c in layout.columns] == [f[0] for f in case.fields]
    assert set(layout.strings) == set(case.strings)
    for key, (_, value) in case.strings.items():
        assert layout.strings[key] == value
    empty = layout.empty_columns(3)
    for name, kind, _, k in case.fields:
        assert empty[name].dtype == DTYPES[kind], name


# --- (1) our encoder -> the reference decoder ----------------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_fast_encode_matches_reference_serializer_and_decoder(case):
    n = 300
    cols = make_columns(case, n, seed=1)
    rows = case.layout().encode(cols, n)
    decode, serialize = reference(case.type_name)
    for i in range(n):
        payload = rows[i].tobytes()
        assert payload == serialize(ref_dict(case, cols, i)), f"{case.id} row {i} bytes"
        check_message(case, decode(payload), cols, i)
        # and our per-message codec agrees with both
        check_message(case, decode_message(message_defs(case.type_name), case.type_name, payload),
                      cols, i)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_write_topic_file_decoded_by_reference_reader(case):
    n = 400
    cols = make_columns(case, n, seed=2)
    log_time = increasing_log_times(n, seed=3)
    data = write_file(WriterSettings(chunk_size=4096, compression="lz4"),
                      lambda w: write_case(w, case, cols, log_time))
    reader = reference_reader(data)
    seen = 0
    for i, (schema, channel, message, decoded) in enumerate(reader.iter_decoded_messages()):
        assert channel.topic == case.topic and channel.message_encoding == "cdr"
        assert schema.name == case.type_name and schema.encoding == "ros2msg"
        assert schema.data.decode() == schema_text(case.type_name)
        assert message.log_time == log_time[i] and message.publish_time == log_time[i]
        assert message.sequence == i
        check_message(case, decoded, cols, i)
        seen += 1
    assert seen == n
    assert reader.get_summary().statistics.chunk_count > 1


def test_write_topic_default_log_time_is_the_stamp():
    case = CASES[CASE_IDS.index("PointStamped")]
    cols = make_columns(case, 200, seed=4)
    data = write_file(WriterSettings(chunk_size=2048), lambda w: write_case(w, case, cols))
    got = [(m.log_time, m.publish_time) for _, _, m in reference_reader(data).iter_messages()]
    want = np.sort(cols["t"], kind="stable")
    assert [g[0] for g in got] == want.tolist() == [g[1] for g in got]


# --- (2) the reference serializer -> our decoders ----------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_reference_serialized_decoded_by_fast_path(case):
    n = 300
    cols = make_columns(case, n, seed=5)
    _, serialize = reference(case.type_name)
    payloads = [serialize(ref_dict(case, cols, i)) for i in range(n)]
    defs = message_defs(case.type_name)
    # the template read off a reference message gives the same layout as the case's
    layout = compile_layout(defs, case.type_name, template_of(defs, case.type_name, payloads[0]))
    assert layout.itemsize == len(payloads[0]) == case.layout().itemsize
    assert layout.strings == case.layout().strings
    rows = np.frombuffer(b"".join(payloads), np.uint8).reshape(n, -1)
    assert layout.matches(rows).all()
    assert_columns_equal(layout.decode(rows), cols, case.id)
    # decode_at into a subset of rows, at unaligned starts inside a bigger buffer
    buf = np.frombuffer(b"\x01\x02\x03" + b"".join(payloads), np.uint8)
    starts = 3 + np.arange(n, dtype=np.int64)[::-2] * layout.itemsize
    target = layout.empty_columns(n)
    sel = np.arange(n, dtype=np.int64)[::-2]
    layout.decode_at(buf, starts, target, sel)
    for name in cols:
        assert target[name][sel].tobytes() == cols[name][sel].tobytes(), name
    for i in (0, 1, n - 1):
        check_message(case, decode_message(defs, case.type_name, payloads[i]), cols, i)


@pytest.mark.parametrize("seekable", [True, False], ids=["file", "pipe"])
@pytest.mark.parametrize("compression", ["zstd", "lz4", ""], ids=["zstd", "lz4", "none"])
def test_reference_written_file_read_by_read_mcap(compression, seekable):
    topics, expect = [], {}
    for k, case in enumerate(CASES):
        n = 150 + 37 * k
        cols = make_columns(case, n, seed=100 + k)
        _, serialize = reference(case.type_name)
        lt = increasing_log_times(n, seed=200 + k, residue=k)
        topics.append((case.topic, case.type_name, [serialize(ref_dict(case, cols, i)) for i in range(n)], lt))
        expect[case.topic] = (case, cols, lt)
    data = write_reference_file(topics, compression, chunk_size=4096)
    rec = read_mcap(io.BytesIO(data) if seekable else NonSeekable(data), None)
    assert rec.complete and rec.chunk_count > 5
    assert set(rec.topics) == set(expect)
    for topic, (case, cols, lt) in expect.items():
        td = rec.topics[topic]
        assert td.type_name == case.type_name
        assert rec.message_counts[topic] == len(lt)
        assert td.log_time.tolist() == lt.tolist()
        assert_columns_equal(td.columns, cols, topic)
        assert td.strings == {k: v for k, (_, v) in case.strings.items()}
        if "t" in cols:
            assert td.t.tolist() == cols["t"].tolist()
        df = td.to_dataframe()
        assert len(df) == len(lt) and df["log_time_ns"].tolist() == lt.tolist()


# --- (3) our files -> the mcap library's indexed, CRC-checking reader --------------------------


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    assert chunk.compression == ""
    return chunk.data


def _all_cases_file(compression: str, chunk_size: int = 4096):
    """A file with every case (distinct log times across topics), metadata and attachments."""
    expect = {}
    plan = []
    for k, case in enumerate(CASES):
        n = 120 + 53 * k
        cols = make_columns(case, n, seed=300 + k)
        lt = increasing_log_times(n, seed=400 + k, residue=k)
        payloads = [r.tobytes() for r in case.layout().encode(cols, n)]
        plan.append((case, cols, lt))
        expect[case.topic] = (case, cols, lt, payloads)
    rng = np.random.default_rng(7)
    metadata = [
        ("armtrack.capture", {"device": "sim", "port": "/dev/ttyUSB0", "rate_hz": "100"}),
        ("armtrack.provenance", {"stage": "calibrate", "version": "0.1", "args": "in.mcap -o out"}),
        ("armtrack.provenance", {"stage": "fuse", "sha256": "ab" * 32, "empty": ""}),
    ]
    attachments = [
        ("calibration.json", json.dumps({"gyro_bias": [0.1, -0.2, 0.3]}).encode(), "application/json",
         1_600_000_000 * NS, 1_600_000_001 * NS),
        ("arm.json", json.dumps({"l1": 0.3, "l2": 0.25}).encode(), "application/json", 0, 0),
        ("blob.bin", rng.integers(0, 256, 5000, dtype=np.uint8).tobytes(), "application/octet-stream",
         2**63 - 1, 5),
        ("empty.txt", b"", "text/plain", 1, 2),
    ]

    def fill(w: McapWriter):
        for case, cols, lt in plan:
            write_case(w, case, cols, lt)
        for name, values in metadata:
            w.add_metadata(name, values)
        for name, blob, media, log_time, create_time in attachments:
            w.add_attachment(name, blob, media, log_time=log_time, create_time=create_time)

    data = write_file(WriterSettings(chunk_size=chunk_size, compression=compression), fill)
    return data, expect, metadata, attachments


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""], ids=["zstd", "lz4", "none"])
def test_writer_file_passes_reference_reader(compression):
    data, expect, metadata, attachments = _all_cases_file(compression)
    reader = reference_reader(data)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    by_topic = {ch.topic: cid for cid, ch in summary.channels.items()}
    assert set(by_topic) == set(expect)
    for topic, cid in by_topic.items():
        ch = summary.channels[cid]
        assert ch.message_encoding == "cdr"
        schema = summary.schemas[ch.schema_id]
        assert schema.name == expect[topic][0].type_name and schema.encoding == "ros2msg"
        assert schema.data == schema_text(schema.name).encode()
    assert len(summary.schemas) == len({c.type_name for c in CASES}) == stats.schema_count
    assert stats.channel_count == len(CASES)
    assert stats.chunk_count == len(summary.chunk_indexes) > 10
    assert all(ci.compression == compression for ci in summary.chunk_indexes)
    assert stats.metadata_count == len(metadata) == len(summary.metadata_indexes)
    assert stats.attachment_count == len(attachments) == len(summary.attachment_indexes)
    all_lt = np.concatenate([e[2] for e in expect.values()])
    assert stats.message_start_time == all_lt.min() and stats.message_end_time == all_lt.max()
    assert stats.message_count == len(all_lt)
    for topic, (_, _, lt, _) in expect.items():
        assert stats.channel_message_counts[by_topic[topic]] == len(lt)
    # chunk index time ranges are consistent and ordered
    starts = [ci.message_start_time for ci in summary.chunk_indexes]
    assert starts == sorted(starts)
    assert all(ci.message_start_time <= ci.message_end_time for ci in summary.chunk_indexes)

    # every message, in log-time order, with the exact payload we encoded
    merged = sorted((int(t), topic, i) for topic, (_, _, lt, _) in expect.items() for i, t in enumerate(lt))
    counts: dict[str, int] = {}
    got = []
    for _, channel, message in reader.iter_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        got.append((message.log_time, channel.topic, message.data))
    assert counts == {t: stats.channel_message_counts[c] for t, c in by_topic.items()}
    assert [(t, topic) for t, topic, _ in got] == [(t, topic) for t, topic, _ in merged]
    assert all(d == expect[topic][3][i] for (_, _, d), (_, topic, i) in zip(got, merged))

    # an indexed query: two topics within a time window
    wanted = [CASES[0].topic, CASES[6].topic]
    lo, hi = int(np.quantile(all_lt, 0.3)), int(np.quantile(all_lt, 0.55))
    sub = [(m.log_time, c.topic, m.data) for _, c, m in
           reader.iter_messages(topics=wanted, starting_at=lo, ending_before=hi)]
    want = [(t, topic, expect[topic][3][i]) for t, topic, i in merged if topic in wanted and lo <= t < hi]
    assert len(want) > 20 and sub == want
    # ... and reversed, and inclusive of both ends
    sub_rev = [(m.log_time, c.topic) for _, c, m in
               reader.iter_messages(topics=wanted, starting_at=lo, ending_before=hi, reverse=True)]
    assert sub_rev == [(t, topic) for t, topic, _ in reversed(want)]
    edge = int(expect[CASES[0].topic][2][10])
    one = [m.log_time for _, _, m in reader.iter_messages(topics=[CASES[0].topic], starting_at=edge,
                                                          ending_at=edge)]
    assert one == [edge]

    # metadata and attachments
    assert [(m.name, m.metadata) for m in reader.iter_metadata()] == metadata
    got_att = [(a.name, a.data, a.media_type, a.log_time, a.create_time) for a in reader.iter_attachments()]
    assert got_att == attachments
    # and our reader reads them back the same
    rec = read_mcap(io.BytesIO(data), [])
    assert rec.metadata == metadata
    assert [(a.name, a.data, a.media_type, a.log_time, a.create_time) for a in rec.attachments] == attachments
    assert rec.attachment("arm.json").data == attachments[1][1]
    assert rec.metadata_records("armtrack.provenance") == [metadata[1][1], metadata[2][1]]


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""], ids=["zstd", "lz4", "none"])
def test_writer_message_indexes_point_at_their_messages(compression):
    """Walk the file's records: each chunk's message indexes list exactly its messages."""
    data, expect, _, _ = _all_cases_file(compression, chunk_size=8192)
    records = list(StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True).records)
    summary = reference_reader(data).get_summary()
    chunk_at = {ci.chunk_start_offset: ci for ci in summary.chunk_indexes}
    n_chunks = 0
    total = 0
    data_end = None
    for j, r in enumerate(records):
        if isinstance(r, DataEnd):
            data_end = r
        if not isinstance(r, Chunk):
            continue
        n_chunks += 1
        raw = _decompress(r)
        assert len(raw) == r.uncompressed_size
        if compression == "lz4":  # the frame's own xxHash32 checks it; the CRC is 0, "not computed"
            assert r.uncompressed_crc == 0 and r.data[4] & 0x04
        else:
            assert zlib.crc32(raw) == r.uncompressed_crc
        # the messages inside the chunk, by offset
        inner, off = {}, 0
        while off < len(raw):
            op, length = struct.unpack_from("<BQ", raw, off)
            assert op == 0x05  # McapWriter puts only messages inside chunks
            cid, _, log_time = struct.unpack_from("<HIQ", raw, off + 9)
            inner[off] = (cid, log_time)
            off += 9 + length
        assert off == len(raw)
        indexes = []
        for r2 in records[j + 1:]:
            if not isinstance(r2, MessageIndex):
                break
            indexes.append(r2)
        listed = {}
        for mi in indexes:
            for log_time, offset in mi.records:
                assert inner[offset] == (mi.channel_id, log_time)
                listed[offset] = mi.channel_id
            assert [t for t, _ in mi.records] == sorted(t for t, _ in mi.records)
        assert set(listed) == set(inner)
        total += len(inner)
        # the chunk index finds this chunk and its message index records
        ci = next(ci for ci in chunk_at.values() if ci.message_start_time == min(t for _, t in inner.values())
                  and ci.uncompressed_size == r.uncompressed_size)
        assert set(ci.message_index_offsets) == {mi.channel_id for mi in indexes}
        for cid, pos in ci.message_index_offsets.items():
            assert data[pos] == 0x07 and struct.unpack_from("<H", data, pos + 9)[0] == cid
        assert data[ci.chunk_start_offset] == 0x06
    assert n_chunks == len(summary.chunk_indexes) > 5
    assert total == sum(len(e[2]) for e in expect.values())
    # the data-section CRC covers everything before the DataEnd record
    assert data_end is not None and data_end.data_section_crc != 0
    start = data.rindex(b"\x0f" + struct.pack("<Q", 4) + struct.pack("<I", data_end.data_section_crc))
    assert zlib.crc32(data[:start]) == data_end.data_section_crc


def test_writer_file_read_back_by_read_mcap():
    data, expect, metadata, _ = _all_cases_file("zstd")
    rec = read_mcap(io.BytesIO(data), None)
    for topic, (case, cols, lt, _) in expect.items():
        td = rec.topic(topic)
        assert_columns_equal(td.columns, cols, topic)
        assert td.log_time.tolist() == lt.tolist()
        assert td.strings == {k: v for k, (_, v) in case.strings.items()}


# --- strings and alignment ---------------------------------------------------------------------

FRAME_IDS = ["", "a", "ab", "abc", "abcd", "abcde", "imu_link_7", "x" * 31, "weiß_µ"]
ALIGN_TYPES = ["armtrack_msgs/msg/BoolStamped", "geometry_msgs/msg/Vector3Stamped",
               "sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState", "armtrack_msgs/msg/Fusion"]


def _with_frame_id(case: Case, frame_id: str) -> Case:
    strings = dict(case.strings)
    strings["frame_id"] = ("header.frame_id", frame_id)
    if "name" in strings:  # odd-length joint names too
        strings["name"] = ("name", [frame_id, frame_id + "x", "", "jnt", frame_id * 2])
    return Case(case.type_name, case.topic, case.fields, strings, case.counts)


@pytest.mark.parametrize("frame_id", FRAME_IDS, ids=[f"len{len(f.encode())}" for f in FRAME_IDS])
@pytest.mark.parametrize("type_name", ALIGN_TYPES, ids=[t.split("/")[-1] for t in ALIGN_TYPES])
def test_frame_id_lengths_shift_alignment_correctly(type_name, frame_id):
    case = _with_frame_id(next(c for c in CASES if c.type_name == type_name), frame_id)
    n = 40
    cols = make_columns(case, n, seed=len(frame_id.encode()))
    decode, serialize = reference(type_name)
    rows = case.layout().encode(cols, n)
    for i in range(n):
        assert rows[i].tobytes() == serialize(ref_dict(case, cols, i))
        check_message(case, decode(rows[i].tobytes()), cols, i)
    data = write_file(WriterSettings(chunk_size=1024, compression=""), lambda w: write_case(w, case, cols))
    td = read_mcap(io.BytesIO(data), [case.topic]).topics[case.topic]
    order = np.argsort(cols["t"], kind="stable")
    assert_columns_equal(td.columns, {k: v[order] for k, v in cols.items()}, frame_id)
    assert td.strings == {k: v for k, (_, v) in case.strings.items()}


def test_topic_with_changing_frame_ids():
    """Same-length and different-length frame ids in one topic: strings become per message."""
    base = CASES[CASE_IDS.index("Imu")]
    ids = np.array(["left", "rght", "forearm_link", "", "left"], dtype=object)
    n = 600
    rng = np.random.default_rng(11)
    # runs of one frame id (as when a device is re-plugged) and single switches
    which = np.repeat(rng.integers(0, len(ids), 60), rng.integers(1, 20, 60))[:n]
    which = np.resize(which, n)
    frame = ids[which]
    cols = make_columns(base, n, seed=12)
    lt = increasing_log_times(n, seed=13)
    payloads = [None] * n
    for fid in set(frame):
        case = _with_frame_id(base, fid)
        sel = np.flatnonzero(frame == fid)
        rows = case.layout().encode({k: v[sel] for k, v in cols.items()}, len(sel))
        for j, i in enumerate(sel):
            payloads[i] = rows[j].tobytes()
    _, serialize = reference(base.type_name)
    for i in range(0, n, 7):
        assert payloads[i] == serialize(ref_dict(_with_frame_id(base, frame[i]), cols, i))

    def fill(w):
        cid = w.add_channel(base.topic, base.type_name, schema_data=schema_text(base.type_name).encode())
        w.write_block(cid, MessageBlock.from_payloads(payloads, lt))

    for data in (write_file(WriterSettings(chunk_size=4096), fill),
                 write_reference_file([(base.topic, base.type_name, payloads, lt)], "lz4")):
        td = read_mcap(io.BytesIO(data), [base.topic]).topics[base.topic]
        assert_columns_equal(td.columns, cols)
        assert isinstance(td.strings["frame_id"], np.ndarray)
        assert td.strings["frame_id"].tolist() == frame.tolist()
        # and the reference agrees, message by message
        decoded = [d for *_, d in reference_reader(data).iter_decoded_messages()]
        assert [d.header.frame_id for d in decoded] == frame.tolist()
        for i in range(0, n, 13):
            check_message(_with_frame_id(base, frame[i]), decoded[i], cols, i)

    # only same-length ids: one layout length, several constants
    same = np.where(frame == "left", "left", "rght").astype(object)
    payloads2 = []
    for i in range(n):
        case = _with_frame_id(base, same[i])
        payloads2.append(case.layout().encode({k: v[i:i + 1] for k, v in cols.items()}, 1)[0].tobytes())
    data = write_reference_file([(base.topic, base.type_name, payloads2, lt)], "", chunk_size=2048)
    td = read_mcap(io.BytesIO(data), [base.topic]).topics[base.topic]
    assert td.strings["frame_id"].tolist() == same.tolist()
    assert_columns_equal(td.columns, cols)


def test_constant_frame_id_stays_a_single_string():
    case = CASES[CASE_IDS.index("BoolStamped")]
    cols = make_columns(case, 500, seed=14)
    data = write_file(WriterSettings(chunk_size=1024), lambda w: write_case(w, case, cols, np.arange(500)))
    td = read_mcap(io.BytesIO(data), [case.topic]).topics[case.topic]
    assert td.strings == {"frame_id": "b"}


# --- time edges -------------------------------------------------------------------------------


def test_stamp_edges_on_the_wire():
    case = CASES[CASE_IDS.index("PointStamped")]
    t = np.array([0, NS - 1, NS, 2 * NS - 1, (2**31 - 1) * NS + NS - 1, 1_700_000_000 * NS + 999_999_999],
                 np.int64)
    cols = {"t": t, "point": np.zeros((len(t), 3))}
    rows = case.layout().encode(cols, len(t))
    for i, v in enumerate(t):
        sec, ns = divmod(int(v), NS)
        assert rows[i, 4:12].tobytes() == struct.pack("<iI", sec, ns)
    decode, serialize = reference(case.type_name)
    for i, v in enumerate(t):
        m = decode(rows[i].tobytes())
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(int(v), NS)
    back = case.layout().decode(rows)
    assert back["t"].tolist() == t.tolist()
    with pytest.raises(ValueError):
        case.layout().encode({"t": np.array([2**31 * NS]), "point": np.zeros((1, 3))}, 1)


# --- JointState sequences: empty and of different lengths --------------------------------------


@pytest.mark.parametrize("counts", [(5, 5, 0), (1, 0, 0), (0, 1, 0), (0, 0, 3), (0, 0, 0), (2, 3, 1)],
                         ids=lambda c: "p%dv%de%d" % c)
@pytest.mark.parametrize("frame_id", ["", "a", "arm"])
def test_joint_state_sequence_alignment(counts, frame_id):
    """Empty float64 sequences take no alignment padding (as in the reference and ROS 2)."""
    t_name = "sensor_msgs/msg/JointState"
    npos, nvel, neff = counts
    names = JOINTS[:max(counts)]
    case = Case(t_name, "/js",
                [("t", "time", "header.stamp", None), ("position", "f64", "position", npos),
                 ("velocity", "f64", "velocity", nvel), ("effort", "f64", "effort", neff)],
                {"frame_id": ("header.frame_id", frame_id), "name": ("name", names)},
                {"position": npos, "velocity": nvel, "effort": neff})
    n = 30
    cols = make_columns(case, n, seed=sum(counts))
    decode, serialize = reference(t_name)
    payloads = [serialize(ref_dict(case, cols, i)) for i in range(n)]
    rows = case.layout().encode(cols, n)
    assert rows.shape[1] == len(payloads[0])
    for i in range(n):
        assert rows[i].tobytes() == payloads[i]
        check_message(case, decode(rows[i].tobytes()), cols, i)
    data = write_reference_file([("/js", t_name, payloads, np.arange(n))], "")
    td = read_mcap(io.BytesIO(data), ["/js"]).topics["/js"]
    assert_columns_equal(td.columns, cols)
    assert td.strings == {"frame_id": frame_id, "name": names}
    # write_topic takes the counts from the column shapes
    out = write_file(WriterSettings(compression=""), lambda w: write_case(w, case, cols, np.arange(n)))
    assert [m.data for *_, m in reference_reader(out).iter_messages()] == payloads


# --- TFMessage ----------------------------------------------------------------------------------


def test_tf_transform_count_follows_the_columns():
    """write_topic infers the number of transforms from the column and string names."""
    case = CASES[CASE_IDS.index("TFMessage")]
    cols = make_columns(case, 50, seed=15)
    lt = np.arange(50) * 10
    frame_id, strings = case.writer_strings()
    inferred = write_file(WriterSettings(compression=""), lambda w: w.write_topic(
        "/tf", case.type_name, cols, strings=strings, log_time=lt))
    explicit = write_file(WriterSettings(compression=""), lambda w: w.write_topic(
        "/tf", case.type_name, cols, strings={**strings, "transforms": 4}, log_time=lt))
    got = [m.data for *_, m in reference_reader(inferred).iter_messages()]
    assert got == [m.data for *_, m in reference_reader(explicit).iter_messages()]
    decoded = [d for *_, d in reference_reader(inferred).iter_decoded_messages()]
    assert all(len(d.transforms) == 4 for d in decoded)
    assert [(x.header.frame_id, x.child_frame_id) for x in decoded[0].transforms] == TF_CHAIN


def test_empty_tf_messages():
    """TFMessages without transforms (valid, if rare) decode to no columns, not a crash."""
    t_name = "tf2_msgs/msg/TFMessage"
    out = io.BytesIO()
    w = Ros2Writer(out, chunk_size=1024)
    schema = w.register_msgdef(t_name, schema_text(t_name))
    for i in range(20):
        w.write_message("/tf", schema, {"transforms": []}, log_time=i, publish_time=i)
    w.finish()
    td = read_mcap(io.BytesIO(out.getvalue()), ["/tf"]).topics["/tf"]
    assert len(td) == 20 and td.columns == {} and td.strings == {}
    assert td.t.tolist() == list(range(20))
    layout = compile_layout(message_defs(t_name), t_name, {})
    rows = layout.encode({}, 3)
    assert rows.tobytes() == reference(t_name)[1]({"transforms": []}) * 3


# --- rcl_interfaces/msg/Log through the per-message codec ------------------------------------

ALPHABET = list("abcdefghijklmnopqrstuvwxyz ABC_.:/0123456789") + ["µ", "°", "ü", "→", "🙂"]


def _random_text(rng, max_len):
    return "".join(rng.choice(ALPHABET, rng.integers(0, max_len + 1)))


def _log_messages(n, seed):
    rng = np.random.default_rng(seed)
    stamps = _stamps(rng, n)
    msgs = []
    for i in range(n):
        sec, ns = divmod(int(stamps[i]), NS)
        msgs.append({
            "stamp": {"sec": sec, "nanosec": ns},
            "level": int(rng.choice([10, 20, 30, 40, 50])),
            "name": rng.choice(["armtrack.capture", "armtrack.fuse", ""]),
            "msg": _random_text(rng, 60),
            "file": _random_text(rng, 9),
            "function": _random_text(rng, 5),
            "line": int(rng.integers(0, 2**32, dtype=np.uint64)),
        })
    return msgs


def _assert_log_equal(got, want):
    get = (lambda m, k: m[k]) if isinstance(got, dict) else getattr
    assert (get(get(got, "stamp"), "sec"), get(get(got, "stamp"), "nanosec")) == (
        want["stamp"]["sec"], want["stamp"]["nanosec"])
    for k in ("level", "name", "msg", "file", "function", "line"):
        assert get(got, k) == want[k], k


def test_log_messages_against_reference():
    t_name = "rcl_interfaces/msg/Log"
    defs = message_defs(t_name)
    decode, serialize = reference(t_name)
    msgs = _log_messages(250, seed=16)
    # encode_message <-> serialize_dynamic, both ways
    for m in msgs:
        ours = encode_message(defs, t_name, m)
        assert ours == serialize(m)
        _assert_log_equal(decode(ours), m)
        _assert_log_equal(decode_message(defs, t_name, ours), m)
    lt = increasing_log_times(len(msgs), seed=17)
    data = write_file(WriterSettings(chunk_size=2048, compression="lz4"),
                      lambda w: w.write_messages("/armtrack/log", t_name, msgs, lt))
    reader = reference_reader(data)
    assert reader.get_summary().statistics.channel_message_counts[1] == len(msgs)
    decoded = list(reader.iter_decoded_messages())
    assert [m.log_time for _, _, m, _ in decoded] == lt.tolist()
    for (_, ch, _, d), m in zip(decoded, msgs):
        assert ch.topic == "/armtrack/log"
        _assert_log_equal(d, m)
    # read_mcap: numeric columns, strings per message
    for source in (data, write_reference_file([("/armtrack/log", t_name, [serialize(m) for m in msgs], lt)])):
        td = read_mcap(io.BytesIO(source), ["/armtrack/log"]).topics["/armtrack/log"]
        assert td.t.tolist() == [m["stamp"]["sec"] * NS + m["stamp"]["nanosec"] for m in msgs]
        assert td["level"].dtype == np.uint8 and td["level"].tolist() == [m["level"] for m in msgs]
        assert td["line"].dtype == np.uint32 and td["line"].tolist() == [m["line"] for m in msgs]
        for k in ("name", "msg", "file", "function"):
            assert list(td.strings[k]) == [m[k] for m in msgs], k


# --- the mcap library's own ROS 2 writer (schemas and channels inside chunks) ------------------


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE],
                         ids=["zstd", "lz4", "none"])
def test_mcap_ros2_writer_file_read_by_read_mcap(compression):
    out = io.BytesIO()
    w = Ros2Writer(out, chunk_size=4096, compression=compression)
    expect = {}
    for k, case in enumerate(CASES):
        n = 100 + 11 * k
        cols = make_columns(case, n, seed=500 + k)
        lt = increasing_log_times(n, seed=600 + k, residue=k)
        schema = w.register_msgdef(case.type_name, schema_text(case.type_name))
        for i in range(n):
            w.write_message(case.topic, schema, ref_dict(case, cols, i), log_time=int(lt[i]),
                            publish_time=int(lt[i]) + 1, sequence=i)
        expect[case.topic] = (case, cols, lt)
    w.finish()
    data = out.getvalue()
    # the file really keeps its schemas and channels inside the chunks
    top = list(StreamReader(io.BytesIO(data), emit_chunks=True).records)
    first_chunk = next(i for i, r in enumerate(top) if isinstance(r, Chunk))
    assert not any(isinstance(r, (McapSchema, McapChannel)) for r in top[:first_chunk])
    for source in (io.BytesIO(data), NonSeekable(data)):
        rec = read_mcap(source, None)
        assert set(rec.topics) == set(expect)
        for topic, (case, cols, lt) in expect.items():
            td = rec.topics[topic]
            assert_columns_equal(td.columns, cols, topic)
            assert td.log_time.tolist() == lt.tolist()
            assert td.strings == {k: v for k, (_, v) in case.strings.items()}


# --- raw passthrough ----------------------------------------------------------------------------


def _passthrough(data: bytes, settings: WriterSettings) -> bytes:
    rec = read_mcap(io.BytesIO(data), [], raw=True)
    out = io.BytesIO()
    w = McapWriter(out, settings)
    for topic, block in rec.raw.items():
        ch = rec.channels[topic]
        cid = w.add_channel(topic, ch.schema.name, ch.schema.encoding, ch.schema.data,
                            ch.message_encoding, ch.metadata)
        w.write_block(cid, block)
    w.finish()
    return out.getvalue()


def _messages(data: bytes) -> dict:
    got: dict = {}
    reader = reference_reader(data)
    for schema, ch, m in reader.iter_messages():
        got.setdefault(ch.topic, []).append((m.log_time, m.publish_time, m.sequence, m.data))
    return got


@pytest.mark.parametrize("compression", ["lz4", ""], ids=["lz4", "none"])
def test_raw_passthrough_is_byte_identical(compression):
    data, expect, _, _ = _all_cases_file("zstd")
    # add the variable-size topics: logs and a topic with changing frame ids
    msgs = _log_messages(120, seed=18)
    ref_file = write_reference_file(
        [("/armtrack/log", "rcl_interfaces/msg/Log",
          [reference("rcl_interfaces/msg/Log")[1](m) for m in msgs], increasing_log_times(120, 19)),
         ("/js", "sensor_msgs/msg/JointState",
          [reference("sensor_msgs/msg/JointState")[1]({"header": {"frame_id": "f" * (i % 5)},
                                                      "name": ["a"] * (i % 3), "position": [0.5] * (i % 3)})
           for i in range(90)], increasing_log_times(90, 20, residue=1))],
        "zstd", chunk_size=1024)
    for source in (data, ref_file):
        copy = _passthrough(source, WriterSettings(chunk_size=4096, compression=compression))
        assert _messages(copy) == _messages(source)
        src_summary = reference_reader(source).get_summary()
        dst_summary = reference_reader(copy).get_summary()
        assert {c.topic: src_summary.schemas[c.schema_id].data for c in src_summary.channels.values()} == {
            c.topic: dst_summary.schemas[c.schema_id].data for c in dst_summary.channels.values()}
    # the payloads are the very bytes our encoder produced
    copied = _messages(_passthrough(data, WriterSettings(compression=compression)))
    for topic, (_, _, lt, payloads) in expect.items():
        assert [d for *_, d in copied[topic]] == payloads
        assert [t for t, *_ in copied[topic]] == lt.tolist()
    # raw for a subset of topics, decoded alongside
    rec = read_mcap(io.BytesIO(data), [CASES[0].topic], raw=[CASES[1].topic])
    assert set(rec.raw) == {CASES[1].topic} and set(rec.topics) == {CASES[0].topic}
    block = rec.raw[CASES[1].topic]
    assert [block.payload(i) for i in range(len(block))] == expect[CASES[1].topic][3]
