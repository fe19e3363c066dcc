"""The layouts ``armtrack import --preset`` knows, and which files of an export each one reads.

A :class:`Preset` is one or more :class:`ExportFile`: BROAD and Movella DOT exports are one CSV
file; the x-IMU3 software writes one CSV file per message type into a folder, and the
magnetometer file has its own timestamps and rate. :func:`export_sources` turns what the user
gave (a file, a folder, a JSON mapping) into the (path, mapping) list that
:func:`armtrack.formats.tables.csv_import.import_sources` imports. Every vendor layout here is
built from the vendor's public documentation; docs/import.md names the document, the version of
the format, and how each unit becomes SI.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from armtrack.formats.errors import CsvFormatError
from armtrack.formats.tables.csv_import import BROAD, CsvMapping, load_mapping_file, read_header

#: x-IMU3 (x-io Technologies), Inertial.csv: timestamps in microseconds since the device started,
#: gyroscope in deg/s, accelerometer in g (x-IMU3 User Manual, "Inertial message"; x-IMU3 API CSV headings).
XIMU3_INERTIAL = CsvMapping(
    time="Timestamp (us)",
    time_unit="us",
    gyro=("Gyroscope X (deg/s)", "Gyroscope Y (deg/s)", "Gyroscope Z (deg/s)"),
    gyro_unit="deg/s",
    accel=("Accelerometer X (g)", "Accelerometer Y (g)", "Accelerometer Z (g)"),
    accel_unit="g",
)
#: x-IMU3 Magnetometer.csv, on the same clock as Inertial.csv but sampled on its own (20 Hz):
#: the field in a.u., 1 a.u. = the ambient field during calibration, about 50 uT (x-IMU3 User Manual).
XIMU3_MAGNETOMETER = CsvMapping(
    time="Timestamp (us)",
    time_unit="us",
    mag=("X (a.u.)", "Y (a.u.)", "Z (a.u.)"),
    mag_unit="a.u.",
)
#: the magnetometer headings earlier x-IMU3 software wrote ("X Axis (a.u.)"); the values are the same
XIMU3_MAGNETOMETER_AXIS_HEADINGS = replace(XIMU3_MAGNETOMETER, mag=("X Axis (a.u.)", "Y Axis (a.u.)", "Z Axis (a.u.)"))

#: Movella (Xsens) DOT CSV export: a preamble of "Key:,value" lines, a blank line, then the column
#: header from PacketCounter on. SampleTimeFine is the device clock in microseconds and wraps at
#: 2**32; Acc_* m/s^2, Gyr_* deg/s, Mag_* a.u. (1 = the field at Xsens' calibration lab, about
#: 40 uT); Quat_* the device's orientation q_LS, scalar first, of the sensor frame S in the local
#: earth frame L, which is ENU by default (Xsens DOT User Manual, sections 4.1 and 4.2). The
#: export holds the columns the user chose in the app: the magnetometer and the quaternion may be absent.
MOVELLA_DOT = CsvMapping(
    time="SampleTimeFine",
    time_unit="us",
    time_wrap=2**32,
    gyro=("Gyr_X", "Gyr_Y", "Gyr_Z"),
    gyro_unit="deg/s",
    accel=("Acc_X", "Acc_Y", "Acc_Z"),
    accel_unit="m/s^2",
    mag=("Mag_X", "Mag_Y", "Mag_Z"),
    mag_unit="a.u.",
    device_orientation=("Quat_W", "Quat_X", "Quat_Y", "Quat_Z"),
    header_marker="PacketCounter",
    optional=("mag", "device_orientation"),
)


@dataclass(frozen=True)
class ExportFile:
    """One CSV file of an export.

    name: the file name the exporter writes into its folder, or None for the file the user gives.
    layouts: the column layouts the exporter has written, newest first; the first one whose
        columns the file has is used.
    required: False if the export may lack this file (then its topics are not written).
    """

    name: str | None
    layouts: tuple[CsvMapping, ...]
    required: bool = True


@dataclass(frozen=True)
class Preset:
    """A known export: its name for --preset, what it is (for --help), and its files."""

    name: str
    description: str
    files: tuple[ExportFile, ...]

    @property
    def reads_folder(self) -> bool:
        """True if the export is a folder of files with fixed names rather than one file."""
        return self.files[0].name is not None


PRESETS = {
    p.name: p
    for p in (
        Preset("broad", "the BROAD benchmark's CSV trials", (ExportFile(None, (BROAD,)),)),
        Preset("movella-dot", "a Movella (Xsens) DOT CSV export", (ExportFile(None, (MOVELLA_DOT,)),)),
        Preset("x-imu3", "the folder of CSV files the x-IMU3 software writes for one device",
               (ExportFile("Inertial.csv", (XIMU3_INERTIAL,)),
                ExportFile("Magnetometer.csv", (XIMU3_MAGNETOMETER, XIMU3_MAGNETOMETER_AXIS_HEADINGS),
                           required=False))),
    )
}


def load_mapping(preset: str | None = None, mapping_file: str | None = None) -> CsvMapping:
    """The mapping of a one-file preset, a JSON mapping file, or the preset with the file's keys overriding it."""
    base = None
    if preset is not None:
        known = _preset(preset)
        if known.reads_folder:
            raise _no_override(known)
        base = known.files[0].layouts[0]
    if mapping_file is None:
        if base is None:
            raise CsvFormatError("give --preset or --mapping FILE.json to say what the columns hold")
        return base
    return load_mapping_file(mapping_file, base)


def export_sources(path: str, preset: str | None = None, mapping_file: str | None = None) -> list[tuple[str, CsvMapping]]:
    """The (file, mapping) pairs to import for what the user gave.

    path: a CSV file, or for a folder preset (x-imu3) the export folder or one of its files.
    preset: a key of PRESETS, or None (then mapping_file says what the columns hold).
    mapping_file: a JSON mapping, alone or overriding a one-file preset's keys.
    """
    known = _preset(preset) if preset is not None else None
    if known is not None and known.reads_folder:
        if mapping_file is not None:
            raise _no_override(known)
        return _folder_sources(path, known)
    mapping = load_mapping(preset, mapping_file)
    if Path(path).is_dir():
        raise CsvFormatError(f"{path} is a folder; " + (f"--preset {preset}" if known else "a --mapping")
                             + " reads one CSV file: give the file")
    if known is not None and mapping_file is None:
        mapping = _matching_layout(path, known.files[0].layouts)
    return [(path, mapping)]


def _preset(name: str) -> Preset:
    if name not in PRESETS:
        raise CsvFormatError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}")
    return PRESETS[name]


def _no_override(preset: Preset) -> CsvFormatError:
    return CsvFormatError(f"--preset {preset.name} reads several files; --mapping cannot override it "
                          f"(import one CSV file with --mapping FILE.json alone)")


def _matching_layout(path: str, layouts: tuple[CsvMapping, ...]) -> CsvMapping:
    """The first layout whose columns the file has; the newest if none has them (the import names what is missing)."""
    if len(layouts) == 1:
        return layouts[0]
    header = read_header(path, layouts[0])
    for layout in layouts:
        if set(layout.without_missing(header).columns()) <= set(header):
            return layout
    return layouts[0]


def _export_folder(path: str, preset: Preset) -> Path:
    """The folder of an export, given as the folder or as one of the files in it."""
    given = Path(path)
    names = [f.name for f in preset.files]
    if given.is_dir():
        folder = given
    elif given.name in names and given.is_file():
        folder = given.parent
    elif given.exists():
        raise CsvFormatError(f"--preset {preset.name} reads {preset.description} ({', '.join(names)}); "
                             f"give that folder or its {names[0]}, not {path}")
    else:
        raise CsvFormatError(f"{path} does not exist")
    if not (folder / names[0]).is_file():
        devices = sorted(d.name for d in folder.iterdir() if (d / names[0]).is_file())
        if devices:
            raise CsvFormatError(f"{folder} holds the exports of {len(devices)} devices ({', '.join(devices)}); "
                                 f"import each device's folder with its own --segment")
        raise CsvFormatError(f"{folder} has no {names[0]}; --preset {preset.name} reads {preset.description}")
    return folder


def _folder_sources(path: str, preset: Preset) -> list[tuple[str, CsvMapping]]:
    folder = _export_folder(path, preset)
    sources = []
    for part in preset.files:
        file = folder / part.name
        if file.is_file():
            sources.append((str(file), _matching_layout(str(file), part.layouts)))
        elif part.required:
            raise CsvFormatError(f"{folder} has no {part.name}; --preset {preset.name} needs it")
    return sources
