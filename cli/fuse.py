"""``armtrack fuse``: orientation of every segment, with and without lever-arm compensation."""

import click

from armtrack.cli.options import RECORDING, segment_option
from armtrack.cli.progress import Progress
from armtrack.pipeline.batch import expand_inputs, output_paths, raise_failures, run_batch
from armtrack.pipeline.fuse import COMPENSATION, FILTERS, GYRO_SAMPLING, fuse_file


@click.command("fuse")
@click.argument("files", nargs=-1, required=True, type=RECORDING)
@click.option("-o", "--output", required=True, type=click.Path(allow_dash=True),
              help="Output MCAP file (- for stdout); a folder for several inputs.")
@click.option("-j", "--jobs", type=click.IntRange(1), default=1, show_default=True,
              help="Files fused at once, each in its own process.")
@click.option("--compensation", type=click.Choice(COMPENSATION), default="both", show_default=True,
              help="Lever-arm compensation of the accelerometers (both: compensated in "
                   "/<segment>/orientation, uncompensated beside it).")
@click.option("--cal", "cal_file", type=click.Path(dir_okay=False),
              help="cal.json to correct raw topics (calibrated topics in the file are used as they are).")
@click.option("--arm", "arm_file", type=click.Path(dir_okay=False),
              help="arm.json with the arm geometry (default: the file's arm.json attachment).")
@click.option("--smoother", is_flag=True,
              help="Offline: disturbances judged over the whole recording, and the Rauch-Tung-Striebel smoother.")
@click.option("--filter", "filter_kind", type=click.Choice(FILTERS), default="armtrack", show_default=True,
              help="armtrack: adaptive observation noise; paper: the paper's fixed R, for comparison.")
@click.option("--gyro-sampling", type=click.Choice(GYRO_SAMPLING), default="auto", show_default=True,
              help="average: each gyro sample is the mean rate over its period (digital IMUs); instant: an "
                   "analog gyro read by an ADC; auto: instant for simulate's and the paper profile's recordings.")
@segment_option
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(files, output, jobs, compensation, cal_file, arm_file, smoother, filter_kind, gyro_sampling,
            segment_map, quiet) -> None:
    """Fuse gyro, accelerometer and magnetometer of every /<segment>/imu into orientations.

    FILES: one recording (an MCAP file, - for stdin, or a ROS 2 bag: its folder or a .db3 file),
    or several, or folders of them; with several, -o is a folder and each result is named after
    its input.

    \b
    Example:
      armtrack simulate --motion fast --seed 1 -o sim.mcap
      armtrack fuse sim.mcap --cal truth_calibration.json -o fused.mcap
    """
    inputs = expand_inputs(list(files))
    outputs = output_paths(inputs, output, ".mcap")
    options = dict(compensation=compensation, cal_file=cal_file, arm_file=arm_file, smoother=smoother,
                   filter_kind=filter_kind, gyro_sampling=gyro_sampling, segment_map=segment_map)
    if len(inputs) == 1:
        report = fuse_file(inputs[0], outputs[0], progress=Progress("fuse", quiet), **options)
        if not quiet:
            click.echo(report.to_text(), err=True)
        return
    results, failures = run_batch(fuse_file, inputs, outputs, jobs, **options)
    if not quiet:
        for source, report in results:
            click.echo(f"{source}:\n{report.to_text()}", err=True)
    raise_failures(failures, len(inputs))
