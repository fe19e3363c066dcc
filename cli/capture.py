"""``armtrack capture``: the sensors' streams (serial ports or recorded bytes) to MCAP."""

import click

from armtrack.cli.options import FINITE, FiniteFloat
from armtrack.cli.live import live_capture, live_options
from armtrack.cli.progress import Progress
from armtrack.device.profiles import PROFILES
from armtrack.errors import ArmtrackError
from armtrack.device.wire_profile import WireProfile
from armtrack.formats.wire.protocols import PROTOCOLS
from armtrack.pipeline.capture.ports import parse_port_specs, port_wire
from armtrack.pipeline.capture.run import CaptureEndedError, capture_file, capture_port


@click.command("capture")
@click.option("--port", "ports", multiple=True, metavar="[SEGMENT=]DEV",
              help="Serial port, e.g. /dev/serial/by-id/usb-... or /dev/ttyUSB0; SEGMENT=DEV names the one sensor "
                   "on it (repeat for two sensors on two ports).")
@click.option("--baud", type=int, default=921600, show_default=True)
@click.option("--from-file", "from_file", metavar="[SEGMENT=]FILE",
              help="Replay recorded bytes from a file (- for stdin) instead of a port; SEGMENT= names the sensor "
                   "(WitMotion, x-IMU3).")
@click.option("--protocol", type=click.Choice(PROTOCOLS), default="binary", show_default=True,
              help="Wire protocol: armtrack's frame (binary is its other name), csv, witmotion, ximu3 "
                   "(docs/wire.md, docs/devices/).")
@click.option("--profile", type=click.Choice(sorted(PROFILES)), default="paper", show_default=True,
              help="Device profile of armtrack's modules: counts to SI.")
@click.option("--rate", type=FINITE, metavar="HZ",
              help="The device's output rate: what --configure sets, and what a WitMotion's stamps follow "
                   "(default 10 Hz, its factory rate).")
@click.option("--configure", is_flag=True, help="First set the device's rate (--rate) and outputs, and say what was set.")
@click.option("--duration", type=FiniteFloat(0, min_open=True), help="Stop after this many seconds (port).")
@click.option("--max-frames", type=click.IntRange(1), help="Stop after this many frames (port).")
@click.option("--flush-interval", type=FINITE, default=2.0, show_default=True,
              help="Seconds between writes to disk (port): a crash loses at most this much.")
@click.option("--reconnect", is_flag=True, help="When a device goes away, wait for it and go on in the same file.")
@click.option("--split-size", type=FINITE, metavar="MB", help="Start a new numbered file after this many megabytes.")
@click.option("--split-duration", type=FINITE, metavar="S", help="Start a new numbered file after this many seconds.")
@click.option("--start-time", type=FiniteFloat(0), help="Replay: the first frame's time, Unix seconds (default 0).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Output MCAP file (- for stdout).")
@live_options
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(ports, baud, from_file, protocol, profile, rate, configure, duration, max_frames, flush_interval,
            reconnect, split_size, split_duration, start_time, output, live, live_host, live_port, quiet) -> None:
    """Samples from the sensors, split into /<segment>/imu and /<segment>/mag.

    \b
    Examples:
      armtrack capture --port /dev/ttyUSB0 --protocol binary -o raw.mcap
      armtrack capture --from-file bytes.bin --protocol binary -o raw.mcap
      armtrack capture --protocol witmotion --baud 115200 --rate 100 --configure \\
          --port upper_arm=/dev/ttyUSB0 --port forearm=/dev/ttyUSB1 -o raw.mcap
      armtrack capture --protocol ximu3 --port forearm=/dev/ttyACM0 -o raw.mcap
      armtrack capture --port /dev/ttyUSB0 -o raw.mcap --live    # and watch it in Foxglove (docs/live.md)
    """
    if bool(ports) == (from_file is not None):
        raise ArmtrackError("give either --port (a live device) or --from-file (recorded bytes)")
    if rate is not None and rate <= 0:
        raise ArmtrackError("--rate must be positive (Hz)")
    if rate is not None and protocol in ("armtrack", "binary", "csv"):
        raise ArmtrackError("--rate: armtrack's frames carry their device's time; --rate serves --protocol witmotion "
                            "(its stamps follow it) and --configure")
    if rate is not None and protocol == "ximu3" and not configure:
        raise ArmtrackError("--rate without --configure: an x-IMU3 stamps its own messages; add --configure to set "
                            "its rate")
    wire = WireProfile.from_device(profile)
    if (split_size is not None and split_size <= 0) or (split_duration is not None and split_duration <= 0):
        raise ArmtrackError("--split-size and --split-duration must be positive")
    split = {"split_bytes": None if split_size is None else int(split_size * 1e6), "split_s": split_duration}
    args = {"port": list(ports), "from_file": from_file, "protocol": protocol, "profile": profile, "rate": rate,
            "configure": configure}
    if from_file is not None and configure:
        raise ArmtrackError("--configure sets a live device: give --port")
    if from_file is None and flush_interval <= 0:
        raise ArmtrackError("--flush-interval must be positive (seconds)")
    specs = parse_port_specs([from_file], "--from-file") if from_file is not None else parse_port_specs(ports)
    start_ns = int(round((start_time or 0) * 1e9))
    view = live_capture(live, port_wire(specs, wire)[0], profile, live_host, live_port,
                        start_ns if from_file is not None else None)
    try:
        if from_file is not None:
            (spec,) = specs
            report = capture_file(spec.path, output, wire, start_ns=start_ns, arguments=args, protocol=protocol,
                                  segment=spec.segment, rate_hz=rate, live=view, **split)
        else:
            say = None if quiet else (lambda text: click.echo(text, err=True))
            try:
                report = capture_port(specs, output, wire, baud=baud, duration_s=duration, max_frames=max_frames,
                                      flush_interval_s=flush_interval, reconnect=reconnect, arguments=args,
                                      status=Progress("capture", quiet), protocol=protocol, configure=configure,
                                      rate_hz=rate, say=say, live=view, **split)
            except CaptureEndedError as e:
                if not quiet:
                    click.echo(e.report.to_text(), err=True)
                raise
    finally:
        shown = view.close() if view is not None else None
    if not quiet:
        click.echo(report.to_text(), err=True)
        if shown:
            click.echo(shown, err=True)
