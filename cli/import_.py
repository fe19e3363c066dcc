"""``armtrack import``: a CSV recording (one file, or a vendor's export folder) into MCAP."""

import click

from armtrack.formats.tables.csv_import import import_sources
from armtrack.formats.tables.presets import PRESETS, export_sources

_PRESET_HELP = "A known layout: " + "; ".join(f"{p.name}: {p.description}" for p in PRESETS.values()) + \
    " (see docs/import.md)."


@click.command("import")
@click.argument("source", type=click.Path())
@click.option("--preset", type=click.Choice(list(PRESETS)), help=_PRESET_HELP)
@click.option("--mapping", "mapping_file", type=click.Path(dir_okay=False),
              help="JSON column mapping (keys: time, time_unit, time_wrap, gyro, gyro_unit, accel, accel_unit, "
                   "mag, mag_unit, device_orientation, orientation, position, position_unit, movement, "
                   "header_marker, optional); with a one-file --preset, its keys override the preset's.")
@click.option("--segment", required=True,
              help="Segment the IMU is on, e.g. forearm: topics /SEGMENT/imu, /SEGMENT/mag.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Output MCAP file (- for stdout).")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(source, preset, mapping_file, segment, output, quiet) -> None:
    """Convert a CSV recording of one IMU (plain or .gz) into an MCAP file.

    SOURCE is a CSV file, or for --preset x-imu3 the folder the x-IMU3 software
    wrote for one device (or its Inertial.csv). Repeated samples are dropped and
    samples slightly out of order are sorted, with a warning; a clock that jumped
    back is an error.

    \b
    Examples:
      armtrack import 02_undisturbed_slow_rotation_B.csv.gz --preset broad --segment forearm -o trial02.mcap
      armtrack import "Logged Data/x-IMU3 673B204B (UDP)" --preset x-imu3 --segment forearm -o arm.mcap
      armtrack import dot_forearm.csv --preset movella-dot --segment forearm -o dot.mcap
      armtrack import log.csv --mapping columns.json --segment upper_arm -o log.mcap
    """
    report = import_sources(export_sources(source, preset, mapping_file), segment, output)
    for w in report.warnings:
        click.echo(f"Warning: {w}", err=True)
    if not quiet:
        click.echo(report.to_text(), err=True)
