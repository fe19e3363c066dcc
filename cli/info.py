"""``armtrack info``: what a recording holds."""

import click

from armtrack.cli.options import RECORDING
from armtrack.pipeline.recordings.info import info_file


@click.command("info")
@click.argument("file", type=RECORDING)
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def command(file: str, as_json: bool) -> None:
    """Topics, types, counts, rates, jitter, gaps, metadata and attachments of FILE.

    FILE: an MCAP file (- for stdin) or a ROS 2 bag (its folder, or a .db3 file); for a bag,
    also what ros2 bag info shows, and which topics the stages take as each segment's sensors.

    \b
    Example:
      armtrack info sample_logs/broad_09_excerpt.mcap
      armtrack info recording.mcap --json | jq '.topics[].rate_hz'
    """
    info = info_file(file)
    click.echo(info.to_json() if as_json else info.to_text())
