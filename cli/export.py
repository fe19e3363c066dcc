"""``armtrack export``: one topic as CSV or Parquet."""

import click

from armtrack.cli.options import RECORDING, segment_option
from armtrack.formats.tables.export import FORMATS, format_for
from armtrack.pipeline.recordings.export import export_file


@click.command("export")
@click.argument("file", type=RECORDING)
@click.option("--topic", required=True, help="The topic to export, e.g. /forearm/imu.")
@click.option("--format", "fmt", type=click.Choice(FORMATS),
              help="Table format [default: from the output's extension, .parquet or .csv; csv otherwise].")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Output file (- for stdout).")
@segment_option
def command(file: str, topic: str, fmt: str, output: str, segment_map) -> None:
    """Export one topic of FILE as a table: t_ns, t_s, log_time_ns, then one column per field.

    Vectors become .x/.y/.z columns and quaternions .w/.x/.y/.z (scalar first). Rows are in
    log-time order. An indexed MCAP file is read a chunk at a time (memory holds a block of
    the table, whatever the recording's length); stdin and bags are read whole.

    \b
    Example:
      armtrack export trial.mcap --topic /forearm/imu --format csv -o forearm_imu.csv
    """
    n = export_file(file, topic, format_for(output, fmt), output, segment_map)
    click.echo(f"exported {n} rows of {topic}", err=True)
