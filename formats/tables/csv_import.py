"""Importing sensor recordings from CSV: the library call behind ``armtrack import``.

A :class:`CsvMapping` says which columns of one CSV file hold time, gyroscope, accelerometer,
magnetometer, a device's own orientation and (optionally) reference data, and in which units;
:mod:`armtrack.formats.tables.presets` names the known layouts. The importer reads only the
mapped columns with pandas, converts them to SI, and writes the DESIGN topics of one segment.
An export of several files (one per sensor, each with its own clock rate) is imported in one
go with :func:`import_sources`: every file keeps its own timestamps.

Timestamps are put in order before anything is written (:func:`armtrack.device.timing.repair_stamps`):
exact repeats (the same stamp with the same values, as loggers that upsample write them) are
dropped, stamps that arrived a few samples out of order are sorted, and each of these is
reported as a warning on stderr and in ``/armtrack/log``. A clock that jumped back cannot be
ordered safely: the import stops with one error that names the file and the first bad stamp, and
writes nothing. So does a stamp repeated with other values, unless the import is told to keep the
first or the last of its rows (``repeated_stamps``). Sensor rows are otherwise never dropped: NaN
values are kept as NaN and reported. What was dropped, sorted and missing (gaps) is counted per
file (:mod:`armtrack.formats.tables.stamps`), printed and stored in the output's metadata.
"""

from __future__ import annotations

import bz2
import gzip
import json
import lzma
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from armtrack.device.timing import RepeatedStampError, StampError, repair_stamps
from armtrack.formats.errors import CsvFormatError
from armtrack.formats.mcap.log_records import log_record
from armtrack.formats.mcap.provenance import PROVENANCE, file_sha256, provenance
from armtrack.formats.mcap.schemas import no_orientation_covariance
from armtrack.formats.mcap.writer import McapWriter
from armtrack.formats.output import atomic_output
from armtrack.formats.remote import display_name
from armtrack.formats.tables.stamps import STAMPS_RECORD, FileStamps
from armtrack.units import DEG, G, GAUSS, MICROTESLA, NANOTESLA

TIME_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
GYRO_UNITS = {"rad/s": 1.0, "deg/s": DEG}
ACCEL_UNITS = {"m/s^2": 1.0, "g": G}
#: "a.u." is relative (1 = the field the device was calibrated in): kept as recorded, see RELATIVE_MAG_UNITS
MAG_UNITS = {"T": 1.0, "mT": 1e-3, "uT": MICROTESLA, "nT": NANOTESLA, "gauss": GAUSS, "a.u.": 1.0}
#: magnetometer units that no factor turns into tesla; the values are written unscaled and a warning says so
RELATIVE_MAG_UNITS = ("a.u.",)
POSITION_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}

#: the column groups of a mapping and how many columns each has
GROUPS = {"gyro": 3, "accel": 3, "mag": 3, "device_orientation": 4, "orientation": 4, "position": 3,
          "movement": 1}

#: how far into a file an exporter's preamble may reach before the column header (header_marker)
MAX_PREAMBLE_LINES = 64

#: openers of the compressed files pandas reads by suffix, for scanning a preamble
_OPENERS = {".gz": gzip.open, ".bz2": bz2.open, ".xz": lzma.open}


@dataclass(frozen=True)
class CsvMapping:
    """Which columns of one CSV file hold what, and their units.

    time: column of sample times; time_unit one of s, ms, us, ns.
    time_wrap: the time column counts modulo this many time units (a device counter that wraps,
        e.g. 2**32 us), or None; each step back by more than half of it is undone before the
        stamps are checked.
    gyro, accel, mag: three column names each (x, y, z in the sensor frame), or None;
        units: gyro rad/s | deg/s, accel m/s^2 | g (specific force; g is standard gravity, armtrack.units.G),
        mag T | mT | uT | nT | gauss, or a.u. (relative to the field of the device's calibration:
        written as recorded, not tesla, and reported).
    device_orientation: four columns (w, x, y, z) of the orientation the device estimated
        itself, q_W<-S in armtrack's world frame (ENU), or None: written to
        /<segment>/orientation/device beside armtrack's own estimate. Rows where it is empty are
        left out of that topic only.
    orientation: four columns of a reference orientation q_W<-S, scalar first (w, x, y, z),
        or None. Rows where it is empty are left out of the reference topic only.
    position: three columns of a reference position, or None; position_unit m | cm | mm.
    movement: a 0/1 column marking the samples that count in the error metric, or None.
    header_marker: the first field of the column-header line when an exporter writes a preamble
        above it (the lines before it are skipped; it must start within MAX_PREAMBLE_LINES lines),
        or None: the first line is the header.
    optional: names of groups (keys of GROUPS) the file may lack; a group whose columns are
        missing is left out instead of being an error.
    """

    time: str
    time_unit: str = "s"
    time_wrap: float | None = None
    gyro: tuple[str, str, str] | None = None
    gyro_unit: str = "rad/s"
    accel: tuple[str, str, str] | None = None
    accel_unit: str = "m/s^2"
    mag: tuple[str, str, str] | None = None
    mag_unit: str = "T"
    device_orientation: tuple[str, str, str, str] | None = None
    orientation: tuple[str, str, str, str] | None = None
    position: tuple[str, str, str] | None = None
    position_unit: str = "m"
    movement: str | None = None
    header_marker: str | None = None
    optional: tuple[str, ...] = ()

    def __post_init__(self):
        for name, table in (
            ("time_unit", TIME_UNITS),
            ("gyro_unit", GYRO_UNITS),
            ("accel_unit", ACCEL_UNITS),
            ("mag_unit", MAG_UNITS),
            ("position_unit", POSITION_UNITS),
        ):
            if getattr(self, name) not in table:
                raise CsvFormatError(
                    f"mapping: {name} {getattr(self, name)!r} is not one of {', '.join(table)}"
                )
        for name, n in GROUPS.items():
            if name != "movement" and getattr(self, name) is not None and len(getattr(self, name)) != n:
                raise CsvFormatError(f"mapping: {name} needs {n} column names, got {len(getattr(self, name))}")
        if isinstance(self.optional, str):
            raise CsvFormatError(f"mapping: optional must be a list of group names, got {self.optional!r}")
        unknown = sorted(set(self.optional) - set(GROUPS))
        if unknown:
            raise CsvFormatError(f"mapping: optional names unknown groups {', '.join(unknown)}; "
                                 f"groups are {', '.join(GROUPS)}")
        if self.time_wrap is not None and not self.time_wrap > 0:
            raise CsvFormatError(f"mapping: time_wrap must be a positive count of {self.time_unit}, "
                                 f"got {self.time_wrap!r}")
        if self.gyro is None and self.accel is None and self.mag is None:
            raise CsvFormatError("mapping: map at least one of gyro, accel and mag")

    def group_columns(self, name: str) -> list[str]:
        """The column names of one group (a key of GROUPS); empty if it is not mapped."""
        cols = getattr(self, name)
        if cols is None:
            return []
        return [cols] if isinstance(cols, str) else list(cols)

    def columns(self) -> list[str]:
        """Every mapped column, time first."""
        out = [self.time]
        for name in GROUPS:
            out += self.group_columns(name)
        return out

    def without_missing(self, have) -> "CsvMapping":
        """This mapping less its optional groups whose columns are not all in ``have`` (column names)."""
        have = set(have)
        gone = {name: None for name in self.optional if not set(self.group_columns(name)) <= have}
        return replace(self, **gone) if gone else self

    @classmethod
    def from_dict(cls, d: dict, base: "CsvMapping | None" = None) -> "CsvMapping":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise CsvFormatError(
                f"mapping: unknown keys {', '.join(unknown)}; known keys are {', '.join(sorted(known))}"
            )
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        if base is not None:
            return replace(base, **values)
        if "time" not in values:
            raise CsvFormatError("mapping: 'time' (the time column) is required")
        return cls(**values)

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


#: BROAD (Laidig et al. 2021): t in s, gyro rad/s, acc m/s^2, mag uT, ENU reference.
BROAD = CsvMapping(
    time="t",
    gyro=("gyr_x", "gyr_y", "gyr_z"),
    accel=("acc_x", "acc_y", "acc_z"),
    mag=("mag_x", "mag_y", "mag_z"),
    mag_unit="uT",
    orientation=("gt_qw", "gt_qx", "gt_qy", "gt_qz"),
    position=("gt_px", "gt_py", "gt_pz"),
    movement="movement",
)


@dataclass
class ImportReport:
    """What an import wrote: samples (rows kept, over all files), messages per topic, warnings, files
    read, and what happened to each file's stamps."""

    samples: int
    topics: dict[str, int]
    warnings: list[str] = field(default_factory=list)
    files: int = 1
    stamps: list[FileStamps] = field(default_factory=list)

    def to_text(self) -> str:
        lines = [f"imported {self.samples} samples" + (f" from {self.files} files" if self.files > 1 else "")]
        lines += [f"  {t}: {n} messages" for t, n in sorted(self.topics.items())]
        lines += [f"  {s.to_text()}" for s in self.stamps if s.eventful()]
        return "\n".join(lines)


@dataclass(frozen=True)
class TopicColumns:
    """One topic to write: its name, ROS 2 type, columns (``t`` int64 ns first) and frame_id."""

    topic: str
    type_name: str
    columns: dict[str, np.ndarray]
    frame_id: str

    def __len__(self) -> int:
        return len(self.columns["t"])


def header_row(path: str, marker: str) -> int:
    """The 0-based line of ``path`` whose first field is ``marker`` (an exporter's column header)."""
    opener = _OPENERS.get(Path(path).suffix.lower(), open)
    try:
        # the preamble is the exporter's free text (a copyright sign in any encoding): never fail on it
        with opener(path, "rt", encoding="utf-8", errors="replace") as f:
            for i, line in zip(range(MAX_PREAMBLE_LINES), f):
                if line.split(",", 1)[0].strip().strip('"').lstrip("\ufeff") == marker:
                    return i
    except FileNotFoundError:
        raise CsvFormatError(f"{path} does not exist") from None
    except (OSError, EOFError) as e:
        raise CsvFormatError(f"{path} is not a readable CSV file ({e})") from None
    raise CsvFormatError(
        f"{path} has no column header starting with {marker!r} in its first {MAX_PREAMBLE_LINES} lines; "
        f"choose the right --preset or map the columns with --mapping FILE.json"
    )


def _csv_options(path: str, mapping: CsvMapping) -> dict:
    """pandas.read_csv options that put the mapping's column header first."""
    if mapping.header_marker is None:
        return {}
    return {"skiprows": header_row(path, mapping.header_marker), "encoding_errors": "replace"}


def read_header(path: str, mapping: CsvMapping) -> list[str]:
    """The column names of a CSV file (plain or compressed), below its preamble if the mapping has one."""
    import pandas as pd

    try:
        header = pd.read_csv(path, nrows=0, **_csv_options(path, mapping))
    except FileNotFoundError:
        raise CsvFormatError(f"{path} does not exist") from None
    except (pd.errors.EmptyDataError, UnicodeDecodeError, OSError, EOFError) as e:
        raise CsvFormatError(f"{path} is not a readable CSV file ({e})") from None
    except pd.errors.ParserError as e:
        raise CsvFormatError(f"{path} is not a valid CSV file ({e})") from None
    return [str(c) for c in header.columns]


def read_table(path: str, mapping: CsvMapping):
    """The mapped columns of a CSV file (plain or compressed) as a float64 DataFrame.

    Optional groups (``mapping.optional``) the file lacks are left out of the table:
    ``mapping.without_missing(table.columns)`` says which groups it holds.
    """
    import pandas as pd

    header = read_header(path, mapping)
    try:
        wanted = mapping.without_missing(header).columns()
    except CsvFormatError:  # every sensor group it maps is optional and absent: name them all below
        wanted = mapping.columns()
    missing = [c for c in wanted if c not in header]
    if missing:
        have = ", ".join(header[:30])
        raise CsvFormatError(
            f"{path} lacks the columns {', '.join(missing)} (it has: {have}); "
            f"choose the right --preset or map the columns with --mapping FILE.json"
        )
    try:
        table = pd.read_csv(path, usecols=wanted, dtype="float64", engine="c", **_csv_options(path, mapping))
    except ValueError as e:
        raise CsvFormatError(f"{path}: a mapped column holds text where numbers belong ({e})") from None
    except (pd.errors.ParserError, EOFError, OSError) as e:
        raise CsvFormatError(f"{path} is damaged: {e}") from None
    if len(table) == 0:
        raise CsvFormatError(f"{path} has a header but no rows")
    return table


def unwrap_counter(t: np.ndarray, modulus: float) -> np.ndarray:
    """Times of a counter that wraps, made continuous: t (n,) in the counter's unit, modulo ``modulus``.

    A step back by more than half the modulus is a wrap (a real clock never jumps that far back
    between two samples); every later sample gets one more modulus added. Smaller steps back are
    left as they are, for :func:`sample_stamps` to sort or refuse (capture's counter, which takes
    every step as forward, would hide them).
    """
    wraps = np.concatenate(([0.0], np.cumsum(np.diff(t) < -modulus / 2)))
    return t + wraps * modulus


def sample_stamps(path: str, table, mapping: CsvMapping,
                  repeated_stamps: str = "error") -> tuple[np.ndarray, np.ndarray, list[str], FileStamps]:
    """The file's stamps in time order: (t_ns (m,) int64, rows (m,) of the table to keep, warnings, counts).

    Exact repeats are dropped and rows a few places out of order are sorted; a stamp repeated with
    other values keeps one row as ``repeated_stamps`` says (REPEATED_STAMPS), or with ``error``
    raises :class:`CsvFormatError`, as does a clock that jumped back, naming the file and the first
    bad stamp.
    """
    t_raw = table[mapping.time].to_numpy()
    if not np.isfinite(t_raw).all():
        bad = np.flatnonzero(~np.isfinite(t_raw))
        raise CsvFormatError(
            f"{path}: {len(bad)} rows have no valid time in column {mapping.time!r} "
            f"(first at data row {bad[0] + 1}); every sample needs a time"
        )
    if mapping.time_wrap is not None:
        t_raw = unwrap_counter(t_raw, mapping.time_wrap)
    t = np.rint(t_raw * TIME_UNITS[mapping.time_unit]).astype(np.int64)
    values = table.drop(columns=[mapping.time]).to_numpy()
    try:
        repair = repair_stamps(t, values, repeated_stamps=repeated_stamps)
    except StampError as e:
        way_in = (", or keep one row of each repeated stamp with --repeated-stamps keep-first (or keep-last)"
                  if isinstance(e, RepeatedStampError) else "")
        raise CsvFormatError(f"{path}: {e}; armtrack does not guess the order of such samples: "
                             f"fix the time column (or split the file at that stamp) and import again{way_in}") from None
    t_kept = t[repair.keep]
    counts = FileStamps.of(display_name(path), repeated_stamps, len(t), repair, t_kept)
    return t_kept, repair.keep, repair.notes(path), counts


def _vector(table, cols, scale: float, what: str, warnings: list[str]) -> np.ndarray:
    """Three columns times ``scale`` as (n, 3); rows with NaN are kept and reported in ``warnings``."""
    v = table[list(cols)].to_numpy() * scale
    nan_rows = int((~np.isfinite(v)).any(axis=1).sum())
    if nan_rows:
        warnings.append(f"{what}: {nan_rows} rows hold NaN or empty values; they are kept as NaN")
    return np.ascontiguousarray(v)


def _quaternion_topic(topic: str, t: np.ndarray, q: np.ndarray, what: str, warnings: list[str]) -> TopicColumns:
    """Unit quaternions (n, 4) scalar first as a QuaternionStamped topic in the world frame; empty rows left out."""
    ok = np.isfinite(q).all(axis=1)
    norm = np.linalg.norm(q[ok], axis=1)
    if len(norm) and np.abs(norm - 1).max() > 1e-3:
        warnings.append(f"{what}: some quaternions are not unit; normalised")
    return TopicColumns(topic, "geometry_msgs/msg/QuaternionStamped",
                        {"t": t[ok], "quaternion": q[ok] / norm[:, None]}, "world")


def source_topics(path: str, mapping: CsvMapping, segment: str,
                  repeated_stamps: str = "error") -> tuple[list[TopicColumns], list[str], FileStamps]:
    """Read one CSV file and turn its mapped columns into the segment's topics, in SI: (topics,
    warnings, what happened to its stamps); ``repeated_stamps`` as :func:`sample_stamps` takes it."""
    table = read_table(path, mapping)
    mapping = mapping.without_missing(table.columns)
    t, rows, warnings, counts = sample_stamps(path, table, mapping, repeated_stamps)
    table = table.iloc[rows]
    topics: list[TopicColumns] = []
    if mapping.gyro or mapping.accel:
        cols = {"t": t, "orientation_covariance": no_orientation_covariance(len(t))}
        if mapping.gyro:
            cols["angular_velocity"] = _vector(table, mapping.gyro, GYRO_UNITS[mapping.gyro_unit], "gyro", warnings)
        if mapping.accel:
            cols["linear_acceleration"] = _vector(table, mapping.accel, ACCEL_UNITS[mapping.accel_unit], "accel",
                                                  warnings)
        topics.append(TopicColumns(f"/{segment}/imu", "sensor_msgs/msg/Imu", cols, segment))
    if mapping.mag:
        m = _vector(table, mapping.mag, MAG_UNITS[mapping.mag_unit], "mag", warnings)
        if mapping.mag_unit in RELATIVE_MAG_UNITS:
            warnings.append(f"mag: {mapping.mag_unit} is a relative unit (1 = the field strength the device was "
                            f"calibrated in), not tesla; /{segment}/mag keeps the values as recorded")
        topics.append(TopicColumns(f"/{segment}/mag", "sensor_msgs/msg/MagneticField",
                                   {"t": t, "magnetic_field": m}, segment))
    if mapping.device_orientation:
        q = table[list(mapping.device_orientation)].to_numpy()
        topics.append(_quaternion_topic(f"/{segment}/orientation/device", t, q, "device orientation", warnings))
    if mapping.orientation:
        q = table[list(mapping.orientation)].to_numpy()
        topics.append(_quaternion_topic(f"/truth/{segment}/orientation", t, q, "reference orientation", warnings))
    if mapping.position:
        p = table[list(mapping.position)].to_numpy() * POSITION_UNITS[mapping.position_unit]
        ok = np.isfinite(p).all(axis=1)
        topics.append(TopicColumns(f"/truth/{segment}/position", "geometry_msgs/msg/PointStamped",
                                   {"t": t[ok], "point": p[ok]}, "reference"))
    if mapping.movement:
        mv = table[mapping.movement].to_numpy()
        topics.append(TopicColumns(f"/truth/{segment}/movement", "armtrack_msgs/msg/BoolStamped",
                                   {"t": t, "data": np.nan_to_num(mv) > 0.5}, segment))
    return topics, warnings, counts


def import_sources(sources: list[tuple[str, CsvMapping]], segment: str, output,
                   repeated_stamps: str = "error") -> ImportReport:
    """Convert the CSV files of one IMU's recording into one MCAP file with the segment's topics.

    sources: (path, mapping) per file, e.g. an export's inertial file and its magnetometer file;
        each file keeps its own timestamps, and no two files may map the same topic.
    segment: the segment the IMU is on (topics /<segment>/imu, /<segment>/mag, ...).
    output: the MCAP file to write, or ``-`` for stdout; nothing is written if any file fails.
    repeated_stamps: what to do with a stamp repeated with other values (REPEATED_STAMPS): ``error``
        (refuse the file), ``keep-first`` or ``keep-last`` (of its rows, in the file's order).
        Exact repeats are dropped whatever it says. Each file's counts go into the report and
        into one ``armtrack.import.stamps`` metadata record.
    """
    if not segment or "/" in segment:
        raise CsvFormatError(f"segment name {segment!r} must be a non-empty name without '/'")
    topics: dict[str, TopicColumns] = {}
    origin: dict[str, str] = {}
    warnings: list[str] = []
    stamps: list[FileStamps] = []
    samples = 0
    for path, mapping in sources:
        found, notes, counts = source_topics(path, mapping, segment, repeated_stamps)
        stamps.append(counts)
        for spec in found:
            if spec.topic in topics:
                raise CsvFormatError(f"{origin[spec.topic]} and {path} both map {spec.topic}; map it in one file only")
            topics[spec.topic], origin[spec.topic] = spec, path
        warnings += notes
        samples += max(len(spec) for spec in found)  # the sensor topics have one message per row kept
    t0 = min(int(spec.columns["t"][0]) for spec in topics.values() if len(spec))
    with atomic_output(output) as f:
        w = McapWriter(f)
        for spec in topics.values():
            w.write_topic(spec.topic, spec.type_name, spec.columns, frame_id=spec.frame_id)
        if warnings:
            w.write_messages(
                "/armtrack/log",
                "rcl_interfaces/msg/Log",
                [log_record(t0, msg, "armtrack.import") for msg in warnings],
                np.full(len(warnings), t0),
            )
        w.add_metadata(
            PROVENANCE,
            provenance(
                "import",
                {"segment": segment, "repeated_stamps": repeated_stamps,
                 "mappings": {path: mapping.to_dict() for path, mapping in sources}},
                {path: file_sha256(path) for path, _ in sources},
            ),
        )
        for counts in stamps:
            w.add_metadata(STAMPS_RECORD, counts.record(segment))
        w.finish()
    return ImportReport(samples, {name: len(spec) for name, spec in topics.items()}, warnings, len(sources), stamps)


def import_csv(path: str, mapping: CsvMapping, segment: str, output, repeated_stamps: str = "error") -> ImportReport:
    """Convert a CSV recording of one IMU into an MCAP file with the segment's topics."""
    return import_sources([(path, mapping)], segment, output, repeated_stamps)


def load_mapping_file(mapping_file: str, base: CsvMapping | None = None) -> CsvMapping:
    """A JSON mapping file (keys: the fields of :class:`CsvMapping`), its keys overriding ``base`` if given."""
    try:
        with open(mapping_file) as f:
            d = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise CsvFormatError(f"cannot read mapping {mapping_file}: {e}") from None
    if not isinstance(d, dict):
        raise CsvFormatError(f"mapping {mapping_file} must be a JSON object")
    return CsvMapping.from_dict(d, base)
