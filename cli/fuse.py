"""``armtrack fuse``: orientation of every segment, with and without lever-arm compensation."""

import click

from armtrack.cli.batch import batch_options, run_files
from armtrack.cli.options import RECORDING, segment_option
from armtrack.cli.progress import Progress
from armtrack.pipeline.fuse import COMPENSATION, FILTERS, GYRO_SAMPLING
from armtrack.pipeline.fuse.magnetometer import MAGNETOMETER


@click.command("fuse")
@click.argument("files", nargs=-1, required=True, type=RECORDING)
@click.option("-o", "--output", required=True, type=click.Path(allow_dash=True),
              help="Output MCAP file (- for stdout); a folder for several inputs (or a URL: s3://..., file://...).")
@batch_options("Files fused")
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
@click.option("--magnetometer", type=click.Choice(MAGNETOMETER), default="auto", show_default=True,
              help="auto: each segment's field is used where it looks calibrated (its norm does not follow the "
                   "orientation), else that segment is fused 6-axis and a warning says why; use: the field as it "
                   "is; ignore: 6-axis. The disturbance gates apply per sample either way.")
@segment_option
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(files, output, jobs, scheduler, skip_existing, compensation, cal_file, arm_file, smoother, filter_kind,
            gyro_sampling, magnetometer, segment_map, quiet) -> None:
    """Fuse gyro, accelerometer and magnetometer of every /<segment>/imu into orientations.

    FILES: one recording (an MCAP file, - for stdin, or a ROS 2 bag: its folder or a .db3 file),
    or several, or folders of them, local or fsspec URLs; with several, -o is a folder, each
    result is named after its input, and batch.csv / batch.json summarize the batch.

    \b
    Example:
      armtrack simulate --motion fast --seed 1 -o sim.mcap
      armtrack fuse sim.mcap --cal truth_calibration.json -o fused.mcap
    """
    options = dict(compensation=compensation, cal_file=cal_file, arm_file=arm_file, smoother=smoother,
                   filter_kind=filter_kind, gyro_sampling=gyro_sampling, magnetometer=magnetometer,
                   segment_map=segment_map)
    run_files("fuse", files, output, options, jobs=jobs, scheduler=scheduler, skip_existing=skip_existing,
              quiet=quiet, here={"progress": Progress("fuse", quiet)})
