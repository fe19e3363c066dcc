"""``armtrack capture``: the sensor modules' stream (serial port or recorded bytes) to MCAP."""

import click

from armtrack.cli.live import live_capture, live_options
from armtrack.cli.progress import Progress
from armtrack.device.profiles import PROFILES
from armtrack.errors import ArmtrackError
from armtrack.device.wire_profile import WireProfile
from armtrack.pipeline.capture.run import PROTOCOLS, capture_file, capture_port


@click.command("capture")
@click.option("--port", help="Serial port, e.g. /dev/serial/by-id/usb-... or /dev/ttyUSB0.")
@click.option("--baud", type=int, default=921600, show_default=True)
@click.option("--from-file", "from_file", type=click.Path(dir_okay=False, allow_dash=True),
              help="Replay recorded bytes from a file (- for stdin) instead of a port.")
@click.option("--protocol", type=click.Choice(PROTOCOLS), default="binary", show_default=True,
              help="Wire protocol (docs/wire.md).")
@click.option("--profile", type=click.Choice(sorted(PROFILES)), default="paper", show_default=True,
              help="Device profile: counts to SI.")
@click.option("--duration", type=float, help="Stop after this many seconds (port).")
@click.option("--max-frames", type=click.IntRange(1), help="Stop after this many frames (port).")
@click.option("--flush-interval", type=float, default=2.0, show_default=True,
              help="Seconds between writes to disk (port): a crash loses at most this much.")
@click.option("--reconnect", is_flag=True, help="When the device goes away, wait for it and go on in the same file.")
@click.option("--split-size", type=float, metavar="MB", help="Start a new numbered file after this many megabytes.")
@click.option("--split-duration", type=float, metavar="S", help="Start a new numbered file after this many seconds.")
@click.option("--start-time", type=float, help="Replay: the first frame's time, Unix seconds (default 0).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Output MCAP file (- for stdout).")
@live_options
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(port, baud, from_file, protocol, profile, duration, max_frames, flush_interval, reconnect, split_size,
            split_duration, start_time, output, live, live_host, live_port, quiet) -> None:
    """Frames from the two sensor modules, split into /<segment>/imu and /<segment>/mag.

    \b
    Examples:
      armtrack capture --port /dev/ttyUSB0 --protocol binary -o raw.mcap
      armtrack capture --from-file bytes.bin --protocol binary -o raw.mcap
      armtrack capture --port /dev/ttyUSB0 -o raw.mcap --live    # and watch it in Foxglove (docs/live.md)
    """
    if (port is None) == (from_file is None):
        raise ArmtrackError("give either --port (a live device) or --from-file (recorded bytes)")
    wire = WireProfile.from_device(profile)
    if (split_size is not None and split_size <= 0) or (split_duration is not None and split_duration <= 0):
        raise ArmtrackError("--split-size and --split-duration must be positive")
    split = {"split_bytes": None if split_size is None else int(split_size * 1e6), "split_s": split_duration}
    args = {"port": port, "from_file": from_file, "protocol": protocol, "profile": profile}
    start_ns = int(round((start_time or 0) * 1e9))
    if from_file is None and flush_interval <= 0:
        raise ArmtrackError("--flush-interval must be positive (seconds)")
    view = live_capture(live, wire, profile, live_host, live_port, start_ns if from_file is not None else None)
    try:
        if from_file is not None:
            report = capture_file(from_file, output, wire, start_ns=start_ns, arguments=args, protocol=protocol,
                                  live=view, **split)
        else:
            report = capture_port(port, output, wire, baud=baud, duration_s=duration, max_frames=max_frames,
                                  flush_interval_s=flush_interval, reconnect=reconnect, arguments=args,
                                  status=Progress("capture", quiet), protocol=protocol, live=view, **split)
    finally:
        shown = view.close() if view is not None else None
    if not quiet:
        click.echo(report.to_text(), err=True)
        if shown:
            click.echo(shown, err=True)
