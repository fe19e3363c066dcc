"""Importing sensor recordings from CSV: the library call behind ``armtrack import``.

A :class:`CsvMapping` says which columns hold time, gyroscope, accelerometer, magnetometer and
(optionally) reference data, and in which units; presets cover known datasets. The importer
reads only the mapped columns with pandas, converts them to SI, and writes the DESIGN topics
of one segment. Rows are never dropped from sensor topics: what was recorded is kept, and
anything odd (NaN, time going backwards) is reported as a warning and logged in the file.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from armtrack.formats.errors import CsvFormatError
from armtrack.formats.mcap.log_records import log_record
from armtrack.formats.output import atomic_output
from armtrack.formats.mcap.provenance import PROVENANCE, file_sha256, provenance
from armtrack.formats.mcap.schemas import no_orientation_covariance
from armtrack.formats.mcap.writer import McapWriter
from armtrack.device.timing import sample_timing

TIME_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
GYRO_UNITS = {"rad/s": 1.0, "deg/s": np.pi / 180.0}
ACCEL_UNITS = {"m/s^2": 1.0, "g": 9.80665}
MAG_UNITS = {"T": 1.0, "mT": 1e-3, "uT": 1e-6, "nT": 1e-9, "gauss": 1e-4}
POSITION_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}


@dataclass(frozen=True)
class CsvMapping:
    """Which CSV columns hold what, and their units.

    time: column of sample times; time_unit one of s, ms, us, ns.
    gyro, accel, mag: three column names each (x, y, z in the sensor frame), or None;
        units: gyro rad/s | deg/s, accel m/s^2 | g (specific force), mag T | mT | uT | nT | gauss.
    orientation: four columns of a reference orientation q_W<-S, scalar first (w, x, y, z),
        or None. Rows where it is empty are left out of the reference topic only.
    position: three columns of a reference position, or None; position_unit m | cm | mm.
    movement: a 0/1 column marking the samples that count in the error metric, or None.
    """

    time: str
    time_unit: str = "s"
    gyro: tuple[str, str, str] | None = None
    gyro_unit: str = "rad/s"
    accel: tuple[str, str, str] | None = None
    accel_unit: str = "m/s^2"
    mag: tuple[str, str, str] | None = None
    mag_unit: str = "T"
    orientation: tuple[str, str, str, str] | None = None
    position: tuple[str, str, str] | None = None
    position_unit: str = "m"
    movement: str | None = None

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
        for name, n in (("gyro", 3), ("accel", 3), ("mag", 3), ("orientation", 4), ("position", 3)):
            cols = getattr(self, name)
            if cols is not None and len(cols) != n:
                raise CsvFormatError(f"mapping: {name} needs {n} column names, got {len(cols)}")
        if self.gyro is None and self.accel is None and self.mag is None:
            raise CsvFormatError("mapping: map at least one of gyro, accel and mag")

    def columns(self) -> list[str]:
        out = [self.time]
        for name in ("gyro", "accel", "mag", "orientation", "position"):
            out += list(getattr(self, name) or ())
        if self.movement:
            out.append(self.movement)
        return out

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
PRESETS = {"broad": BROAD}


def load_mapping(preset: str | None = None, mapping_file: str | None = None) -> CsvMapping:
    """A preset, a JSON mapping file, or a preset with the file's keys overriding it."""
    base = None
    if preset is not None:
        if preset not in PRESETS:
            raise CsvFormatError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}")
        base = PRESETS[preset]
    if mapping_file is None:
        if base is None:
            raise CsvFormatError("give --preset or --mapping FILE.json to say what the columns hold")
        return base
    try:
        with open(mapping_file) as f:
            d = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise CsvFormatError(f"cannot read mapping {mapping_file}: {e}") from None
    if not isinstance(d, dict):
        raise CsvFormatError(f"mapping {mapping_file} must be a JSON object")
    return CsvMapping.from_dict(d, base)


@dataclass
class ImportReport:
    samples: int
    topics: dict[str, int]
    warnings: list[str] = field(default_factory=list)

    def to_text(self) -> str:
        lines = [f"imported {self.samples} samples"]
        lines += [f"  {t}: {n} messages" for t, n in sorted(self.topics.items())]
        return "\n".join(lines)


def read_table(path: str, mapping: CsvMapping):
    """The mapped columns of a CSV file (plain or compressed) as a float64 DataFrame."""
    import pandas as pd

    wanted = mapping.columns()
    try:
        header = pd.read_csv(path, nrows=0)
    except FileNotFoundError:
        raise CsvFormatError(f"{path} does not exist") from None
    except (pd.errors.EmptyDataError, UnicodeDecodeError, OSError, EOFError) as e:
        raise CsvFormatError(f"{path} is not a readable CSV file ({e})") from None
    except pd.errors.ParserError as e:
        raise CsvFormatError(f"{path} is not a valid CSV file ({e})") from None
    missing = [c for c in wanted if c not in header.columns]
    if missing:
        have = ", ".join(map(str, header.columns[:30]))
        raise CsvFormatError(
            f"{path} lacks the columns {', '.join(missing)} (it has: {have}); "
            f"choose the right --preset or map the columns with --mapping FILE.json"
        )
    try:
        table = pd.read_csv(path, usecols=wanted, dtype="float64", engine="c")
    except ValueError as e:
        raise CsvFormatError(f"{path}: a mapped column holds text where numbers belong ({e})") from None
    except (pd.errors.ParserError, EOFError, OSError) as e:
        raise CsvFormatError(f"{path} is damaged: {e}") from None
    if len(table) == 0:
        raise CsvFormatError(f"{path} has a header but no rows")
    return table


def import_csv(path: str, mapping: CsvMapping, segment: str, output) -> ImportReport:
    """Convert a CSV recording of one IMU into an MCAP file with the segment's topics."""
    if not segment or "/" in segment:
        raise CsvFormatError(f"segment name {segment!r} must be a non-empty name without '/'")
    table = read_table(path, mapping)
    warnings: list[str] = []
    t_raw = table[mapping.time].to_numpy()
    if not np.isfinite(t_raw).all():
        bad = np.flatnonzero(~np.isfinite(t_raw))
        raise CsvFormatError(
            f"{path}: {len(bad)} rows have no valid time in column {mapping.time!r} "
            f"(first at data row {bad[0] + 1}); every sample needs a time"
        )
    t = np.rint(t_raw * TIME_UNITS[mapping.time_unit]).astype(np.int64)
    timing = sample_timing(t)
    if timing.backwards or timing.duplicates:
        warnings.append(
            f"time goes backwards {timing.backwards} times and repeats {timing.duplicates} times; "
            f"samples are kept in file order"
        )

    def vec(cols, scale, what):
        v = table[list(cols)].to_numpy() * scale
        nan_rows = int((~np.isfinite(v)).any(axis=1).sum())
        if nan_rows:
            warnings.append(f"{what}: {nan_rows} rows hold NaN or empty values; they are kept as NaN")
        return np.ascontiguousarray(v)

    topics: dict[str, int] = {}
    with atomic_output(output) as f:
        w = McapWriter(f)
        if mapping.gyro or mapping.accel:
            cols = {"t": t, "orientation_covariance": no_orientation_covariance(len(t))}
            if mapping.gyro:
                cols["angular_velocity"] = vec(mapping.gyro, GYRO_UNITS[mapping.gyro_unit], "gyro")
            if mapping.accel:
                cols["linear_acceleration"] = vec(mapping.accel, ACCEL_UNITS[mapping.accel_unit], "accel")
            w.write_topic(f"/{segment}/imu", "sensor_msgs/msg/Imu", cols, frame_id=segment)
            topics[f"/{segment}/imu"] = len(t)
        if mapping.mag:
            m = vec(mapping.mag, MAG_UNITS[mapping.mag_unit], "mag")
            w.write_topic(f"/{segment}/mag", "sensor_msgs/msg/MagneticField",
                          {"t": t, "magnetic_field": m}, frame_id=segment)
            topics[f"/{segment}/mag"] = len(t)
        if mapping.orientation:
            q = table[list(mapping.orientation)].to_numpy()
            ok = np.isfinite(q).all(axis=1)
            norm = np.linalg.norm(q[ok], axis=1)
            if len(norm) and np.abs(norm - 1).max() > 1e-3:
                warnings.append("reference orientation: some quaternions are not unit; normalised")
            q = q[ok] / norm[:, None]
            topic = f"/truth/{segment}/orientation"
            w.write_topic(topic, "geometry_msgs/msg/QuaternionStamped",
                          {"t": t[ok], "quaternion": q}, frame_id="world")
            topics[topic] = int(ok.sum())
        if mapping.position:
            p = table[list(mapping.position)].to_numpy() * POSITION_UNITS[mapping.position_unit]
            ok = np.isfinite(p).all(axis=1)
            topic = f"/truth/{segment}/position"
            w.write_topic(topic, "geometry_msgs/msg/PointStamped",
                          {"t": t[ok], "point": p[ok]}, frame_id="reference")
            topics[topic] = int(ok.sum())
        if mapping.movement:
            mv = table[mapping.movement].to_numpy()
            topic = f"/truth/{segment}/movement"
            w.write_topic(topic, "armtrack_msgs/msg/BoolStamped",
                          {"t": t, "data": np.nan_to_num(mv) > 0.5}, frame_id=segment)
            topics[topic] = len(t)
        if warnings:
            w.write_messages(
                "/armtrack/log",
                "rcl_interfaces/msg/Log",
                [log_record(int(t[0]), msg, "armtrack.import") for msg in warnings],
                np.full(len(warnings), t[0]),
            )
        w.add_metadata(
            PROVENANCE,
            provenance(
                "import",
                {"segment": segment, "mapping": mapping.to_dict()},
                {path: file_sha256(path)},
            ),
        )
        w.finish()
    return ImportReport(len(t), topics, warnings)
