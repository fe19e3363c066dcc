"""``armtrack emulate``: a recording streamed as device frames, to a port, a file or stdout."""

import click

from armtrack.cli.options import FiniteFloat
from armtrack.device.profiles import PROFILES
from armtrack.device.wire_profile import WireProfile
from armtrack.formats.wire.protocols import PROTOCOLS
from armtrack.pipeline.capture.emulate import Faults
from armtrack.pipeline.capture.emulate_devices import emulate_protocol


@click.command("emulate")
@click.argument("file", type=click.Path(dir_okay=False, allow_dash=True))
@click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=True),
              help="Bytes file, or - for stdout.")
@click.option("--port", help="A pty or serial device to write to (e.g. the slave side of a pty pair).")
@click.option("--protocol", type=click.Choice(PROTOCOLS), default="binary", show_default=True,
              help="armtrack's frame (binary), csv, or a device: witmotion, ximu3 (one segment, --segment).")
@click.option("--segment", help="witmotion, ximu3: the segment whose sensor to emulate (default: the first).")
@click.option("--ascii", "ascii_", is_flag=True, help="ximu3: ASCII messages instead of binary.")
@click.option("--profile", type=click.Choice(sorted(PROFILES)), default="paper", show_default=True)
@click.option("--speed", type=FiniteFloat(0, min_open=True),
              help="1 real time, 10 ten times faster (default: as fast as possible).")
@click.option("--junk", type=FiniteFloat(0, 1), default=0.0, help="Junk bursts per frame (fraction).")
@click.option("--bit-flips", type=FiniteFloat(0, 1), default=0.0, help="Fraction of frames with one bit flipped.")
@click.option("--drop", type=FiniteFloat(0, 1), default=0.0, help="Fraction of frames not sent.")
@click.option("--disconnect", type=FiniteFloat(0), metavar="S", help="Stop sending after S seconds of the recording.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seeds the faults.")
def command(file, output, port, protocol, segment, ascii_, profile, speed, junk, bit_flips, drop, disconnect,
            seed) -> None:
    """Stream FILE's IMU and magnetometer samples as the sensors would send them.

    \b
    Example:
      armtrack simulate --motion fast -o sim.mcap
      armtrack emulate sim.mcap --bit-flips 0.01 --junk 0.01 -o bytes.bin
      armtrack capture --from-file bytes.bin -o raw.mcap
      armtrack emulate sim.mcap --protocol witmotion --segment forearm -o wit.bin
      armtrack capture --from-file forearm=wit.bin --protocol witmotion --rate 100 -o raw.mcap
    """
    if (output is None) == (port is None):
        raise click.UsageError("give either -o (a file or -) or --port")
    if ascii_ and protocol != "ximu3":
        raise click.UsageError("--ascii is for --protocol ximu3")
    report = emulate_protocol(file, output or port, WireProfile.from_device(profile),
                              Faults(junk, bit_flips, drop, disconnect, seed), speed, protocol, segment, ascii_)
    click.echo(report.to_text(), err=True)
