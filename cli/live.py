"""The options of the live view (``capture --live``, ``replay --live``), shared by both commands."""

import click

from armtrack.errors import ArmtrackError
from armtrack.pipeline.live.server import DEFAULT_HOST, DEFAULT_PORT


def live_options(command):
    """--live, --live-host, --live-port."""
    for option in reversed((
        click.option("--live", is_flag=True,
                     help="Serve the data live over the Foxglove WebSocket protocol (needs armtrack[live]; docs/live.md)."),
        click.option("--live-host", default=DEFAULT_HOST, show_default=True,
                     help="Address the live view listens on; another than this machine's own only when you name it."),
        click.option("--live-port", type=click.IntRange(0, 65535), default=DEFAULT_PORT, show_default=True,
                     help="Port of the live view (0: any free one; the address is printed)."),
    )):
        command = option(command)
    return command


def check_live(live: bool, host: str, port: int) -> None:
    """--live-host and --live-port mean something only with --live: say so rather than ignore them."""
    if not live and (host != DEFAULT_HOST or port != DEFAULT_PORT):
        raise ArmtrackError("--live-host and --live-port need --live")


def live_capture(live: bool, wire, profile: str, host: str, port: int, start_ns):
    """capture's live view (or None without --live)."""
    check_live(live, host, port)
    if not live:
        return None
    from armtrack.pipeline.live.capture import LiveCapture

    return LiveCapture(wire, profile, host, port, start_ns=start_ns)
