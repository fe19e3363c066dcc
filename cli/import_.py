"""``armtrack import``: a CSV recording into MCAP."""

import click

from armtrack.formats.tables.csv_import import PRESETS, import_csv, load_mapping


@click.command("import")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--preset", type=click.Choice(sorted(PRESETS)), help="A known layout (broad: the BROAD benchmark).")
@click.option("--mapping", "mapping_file", type=click.Path(dir_okay=False),
              help="JSON column mapping (keys: time, time_unit, gyro, gyro_unit, accel, accel_unit, "
                   "mag, mag_unit, orientation, position, position_unit, movement); with --preset, "
                   "its keys override the preset's.")
@click.option("--segment", required=True, help="Segment the IMU is on, e.g. forearm: topics /SEGMENT/imu, /SEGMENT/mag.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Output MCAP file (- for stdout).")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(file, preset, mapping_file, segment, output, quiet) -> None:
    """Convert a CSV recording of one IMU (plain or .gz) into an MCAP file.

    \b
    Examples:
      armtrack import 02_undisturbed_slow_rotation_B.csv.gz --preset broad --segment forearm -o trial02.mcap
      armtrack import log.csv --mapping columns.json --segment upper_arm -o log.mcap
    """
    report = import_csv(file, load_mapping(preset, mapping_file), segment, output)
    for w in report.warnings:
        click.echo(f"Warning: {w}", err=True)
    if not quiet:
        click.echo(report.to_text(), err=True)
