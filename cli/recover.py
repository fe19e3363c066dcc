"""``armtrack recover``: rescue a truncated or unfinished recording."""

import click

from armtrack.formats.mcap.recover import recover


@click.command("recover")
@click.argument("file", type=click.Path(dir_okay=False, allow_dash=True))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="The repaired file (- for stdout).")
def command(file: str, output: str) -> None:
    """Rewrite a truncated or unfinished MCAP FILE, keeping every complete chunk.

    Metadata, attachments and every message in a chunk that checks out are kept; a chunk
    cut off by the crash is dropped. The result has a full summary and indexes.

    \b
    Example:
      armtrack recover crashed.mcap -o repaired.mcap
    """
    report = recover(file, output)
    click.echo(report.to_text(), err=True)
