"""``armtrack import``: a CSV recording (one file, or a vendor's export folder) into MCAP."""

import click

from armtrack.device.timing import REPEATED_STAMPS
from armtrack.errors import ArmtrackError
from armtrack.formats.tables.csv_import import import_sources
from armtrack.formats.tables.presets import PRESETS, export_sources
from armtrack.pipeline.recordings.merge import SYNC, import_and_merge, parse_clock_options

_PRESET_HELP = "A known layout: " + "; ".join(f"{p.name}: {p.description}" for p in PRESETS.values()) + \
    " (see docs/import.md)."


@click.command("import")
@click.argument("sources", nargs=-1, required=True, type=click.Path())
@click.option("--preset", type=click.Choice(list(PRESETS)), help=_PRESET_HELP)
@click.option("--mapping", "mapping_file", type=click.Path(dir_okay=False),
              help="JSON column mapping (keys: time, time_unit, time_wrap, gyro, gyro_unit, accel, accel_unit, "
                   "mag, mag_unit, device_orientation, orientation, position, position_unit, movement, "
                   "header_marker, optional); with a one-file --preset, its keys override the preset's.")
@click.option("--segment", "segments", required=True, multiple=True,
              help="Segment the IMU is on, e.g. forearm: topics /SEGMENT/imu, /SEGMENT/mag (one per SOURCE, in order).")
@click.option("--sync", type=click.Choice(SYNC),
              help="With several SOURCES (one sensor each, each on its own clock): how their clocks are aligned, "
                   "as armtrack merge does it (tap, motion, none).")
@click.option("--offset", "offsets", multiple=True, metavar="SEG=S", help="As armtrack merge's --offset.")
@click.option("--drift", "drifts", multiple=True, metavar="SEG=PPM", help="As armtrack merge's --drift.")
@click.option("--repeated-stamps", type=click.Choice(REPEATED_STAMPS), default="error", show_default=True,
              help="A stamp repeated with other values (not an exact repeat, which is always dropped): refuse "
                   "the file (error), or keep the first or the last of its rows; what was dropped is counted "
                   "in the summary and in the output's metadata.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Output MCAP file (- for stdout).")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(sources, preset, mapping_file, segments, sync, offsets, drifts, repeated_stamps, output, quiet) -> None:
    """Convert a CSV recording of one IMU (plain or .gz) into an MCAP file.

    SOURCE is a CSV file, or for --preset x-imu3 the folder the x-IMU3 software
    wrote for one device (or its Inertial.csv). Repeated samples are dropped and
    samples slightly out of order are sorted, with a warning; a clock that jumped
    back is an error, and so is a stamp repeated with other values unless
    --repeated-stamps says which of its rows to keep. Several SOURCES, one sensor
    each with its own --segment, are imported and merged into one recording,
    their clocks aligned (--sync).

    \b
    Examples:
      armtrack import 02_undisturbed_slow_rotation_B.csv.gz --preset broad --segment forearm -o trial02.mcap
      armtrack import "Logged Data/x-IMU3 673B204B (UDP)" --preset x-imu3 --segment forearm -o arm.mcap
      armtrack import dot_forearm.csv --preset movella-dot --segment forearm -o dot.mcap
      armtrack import log.csv --mapping columns.json --segment upper_arm -o log.mcap
      armtrack import pendulum.csv --mapping columns.json --segment forearm --repeated-stamps keep-first -o p.mcap
      armtrack import dot_upper.csv dot_forearm.csv --preset movella-dot --segment upper_arm --segment forearm \\
        --sync tap -o arm.mcap
    """
    if len(sources) == 1 and len(segments) == 1:
        if sync or offsets or drifts:
            raise ArmtrackError("--sync, --offset and --drift align several recordings; one was given")
        reports = [import_sources(export_sources(sources[0], preset, mapping_file), segments[0], output,
                                  repeated_stamps)]
        merged = None
    else:
        reports, merged = import_and_merge([export_sources(s, preset, mapping_file) for s in sources], list(segments),
                                           output, repeated_stamps, sync=sync,
                                           offsets=parse_clock_options(offsets, "offset", "s"),
                                           drifts=parse_clock_options(drifts, "drift", "ppm"))
    for report in reports:
        for w in report.warnings:
            click.echo(f"Warning: {w}", err=True)
    if not quiet:
        for report in reports:
            click.echo(report.to_text(), err=True)
        if merged is not None:
            click.echo(merged.to_text(), err=True)
