"""``armtrack merge``: recordings of one arm made apart, each on its own clock, as one recording."""

import click

from armtrack.cli.options import RECORDING
from armtrack.pipeline.recordings.merge import SYNC, merge_files, parse_clock_options


@click.command("merge")
@click.argument("files", nargs=-1, required=True, type=RECORDING)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Output MCAP file (- for stdout).")
@click.option("--sync", type=click.Choice(SYNC),
              help="How the clocks are aligned: tap (the sensors tapped together at the start and the end), motion "
                   "(the correlation of the segments' angular rates where they move together), none (one clock).")
@click.option("--offset", "offsets", multiple=True, metavar="SEG=S",
              help="SEG's clock minus the reference's at the reference's first sample, s (repeatable).")
@click.option("--drift", "drifts", multiple=True, metavar="SEG=PPM",
              help="How much faster SEG's clock runs than the reference's, ppm (repeatable).")
@click.option("--reference", metavar="SEG", help="The segment whose file's clock the others are mapped onto "
                                                 "[default: the first file's].")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(files, output, sync, offsets, drifts, reference, quiet) -> None:
    """Merge FILES (one per sensor module, each with its own segments) into one recording.

    Each file's stamps are mapped onto the reference clock (nothing is resampled); the offset,
    the drift and the residual of each alignment are printed.

    \b
    Example:
      armtrack simulate --motion fast --duration 120 --split-clocks --sync-taps -o pair
      armtrack merge pair/upper_arm.mcap pair/forearm.mcap --sync tap -o arm.mcap
    """
    report = merge_files(list(files), output, sync=sync, offsets=parse_clock_options(offsets, "offset", "s"),
                         drifts=parse_clock_options(drifts, "drift", "ppm"), reference=reference)
    if not quiet:
        click.echo(report.to_text(), err=True)
