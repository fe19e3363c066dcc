"""``armtrack replay``: a recording served live, as ``capture --live`` serves a capture."""

import click

from armtrack.cli.options import FiniteFloat
from armtrack.cli.live import check_live, live_options
from armtrack.errors import ArmtrackError


@click.command("replay")
@click.argument("file", type=click.Path(dir_okay=True, allow_dash=True))
@live_options
@click.option("--speed", type=FiniteFloat(0, min_open=True), default=1.0, show_default=True,
              help="1 the recorded pace, 10 ten times faster.")
@click.option("--loop", is_flag=True, help="Start again at the end (until Ctrl-C).")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but the address and errors.")
def command(file, live, live_host, live_port, speed, loop, quiet) -> None:
    """Serve FILE's sensors, fused orientations and arm live over the Foxglove WebSocket protocol.

    \b
    Examples:
      armtrack replay sim.mcap --live                 # then in Foxglove: Open connection > Foxglove WebSocket
      armtrack replay raw.mcap --live --speed 4 --loop
    """
    check_live(live, live_host, live_port)
    if not live:
        raise ArmtrackError("replay serves a recording live: give --live (docs/live.md)")
    from armtrack.pipeline.live.replay import replay_live

    report = replay_live(file, host=live_host, port=live_port, speed=speed, loop=loop)
    if not quiet:
        click.echo(report.to_text(), err=True)
