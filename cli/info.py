"""``armtrack info``: what a recording holds."""

import click

from armtrack.formats.mcap.inspect import describe


@click.command("info")
@click.argument("file", type=click.Path(dir_okay=False, allow_dash=True))
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def command(file: str, as_json: bool) -> None:
    """Topics, types, counts, rates, jitter, gaps, metadata and attachments of FILE.

    \b
    Example:
      armtrack info sample_logs/broad_09_excerpt.mcap
      armtrack info recording.mcap --json | jq '.topics[].rate_hz'
    """
    info = describe(file)
    click.echo(info.to_json() if as_json else info.to_text())
