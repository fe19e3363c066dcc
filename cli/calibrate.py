"""``armtrack calibrate``: fit sensor calibrations from a recording, and apply them."""

import click

from armtrack.calibration.fit import CalibrationSettings
from armtrack.cli.options import RECORDING, FiniteFloat, segment_option
from armtrack.pipeline.calibrate.allan import allan_file
from armtrack.cli.batch import batch_options, run_files
from armtrack.pipeline.calibrate.run import fit_file
from armtrack.calibration.magnetometer import MODELS
from armtrack.units import STANDARD_GRAVITY


@click.group("calibrate")
def command() -> None:
    """Gyro bias, accelerometer scale/bias/misalignment, magnetometer hard and soft iron.

    \b
    Example:
      armtrack simulate --motion calibration --seed 1 -o cal_session.mcap
      armtrack calibrate fit cal_session.mcap -o cal.json
      armtrack calibrate apply session.mcap --cal cal.json -o calibrated.mcap
    """


@command.command("fit")
@click.argument("file", type=RECORDING)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="cal.json to write (- for stdout).")
@click.option("--gyro", is_flag=True, help="Fit the gyroscope (bias, noise, scale and misalignment).")
@click.option("--accel", is_flag=True, help="Fit the accelerometer (bias, scale, misalignment).")
@click.option("--mag", is_flag=True, help="Fit the magnetometer (hard and soft iron).")
@click.option("--mag-model", type=click.Choice(MODELS), default="auto", show_default=True,
              help="Soft-iron model; auto picks by the Bayesian information criterion.")
@click.option("--field-strength", type=FiniteFloat(0, min_open=True), metavar="UT",
              help="Local geomagnetic field, microtesla, to scale the calibrated field to (e.g. from WMM).")
@click.option("--gravity", type=FiniteFloat(0, min_open=True), default=STANDARD_GRAVITY, show_default=True,
              help="Local gravity, m/s^2.")
@click.option("--no-gyro-matrix", is_flag=True, help="Fit only the gyro bias, not its scale and misalignment.")
@click.option("--start", "start_s", type=FiniteFloat(0), metavar="S", help="Fit from this many seconds into the recording.")
@click.option("--end", "end_s", type=FiniteFloat(0), metavar="S", help="Fit up to this many seconds into the recording.")
@click.option("--skip-nan", is_flag=True, help="Leave samples with NaN out instead of stopping.")
@segment_option
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def fit(file, output, gyro, accel, mag, mag_model, field_strength, gravity, no_gyro_matrix, start_s, end_s, skip_nan,
        segment_map, quiet) -> None:
    """Fit every sensor of every /<segment>/imu in FILE (all three unless some are named)."""
    sensors = tuple(name for name, on in (("gyroscope", gyro), ("accelerometer", accel), ("magnetometer", mag)) if on)
    settings = CalibrationSettings(
        sensors=sensors or ("gyroscope", "accelerometer", "magnetometer"), mag_model=mag_model,
        field_strength=None if field_strength is None else field_strength * 1e-6, gravity=gravity,
        gyro_matrix=not no_gyro_matrix)
    report = fit_file(file, output, settings, skip_nan=skip_nan, start_s=start_s, end_s=end_s,
                      segment_map=segment_map)
    if not quiet:
        click.echo(report.to_text(), err=True)


@command.command("apply")
@click.argument("files", nargs=-1, required=True, type=RECORDING)
@click.option("--cal", "cal_file", required=True, type=click.Path(dir_okay=False), help="cal.json from calibrate fit.")
@click.option("-o", "--output", required=True, type=click.Path(allow_dash=True),
              help="Output MCAP file (- for stdout); a folder for several inputs.")
@batch_options("Files")
@segment_option
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def apply(files, cal_file, output, jobs, scheduler, skip_existing, segment_map, quiet) -> None:
    """Add /<segment>/imu/calibrated and /<segment>/mag/calibrated to the topics of FILES."""
    run_files("calibrate apply", files, output, dict(cal_file=cal_file, segment_map=segment_map), jobs=jobs,
              scheduler=scheduler, skip_existing=skip_existing, quiet=quiet)


@command.command("allan")
@click.argument("file", type=RECORDING)
@click.option("--segment", "segment_map", multiple=True, metavar="NAME[=IMU_TOPIC[,MAG_TOPIC]]",
              help="Which segment (default: the first), and, for a bag, which topics are its sensors.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="PNG plot to write.")
@click.option("--whole", is_flag=True, help="Use the whole recording, not its longest still interval.")
def allan(file, segment_map, output, whole) -> None:
    """Allan deviation of a gyroscope: angle random walk and bias instability, with a plot."""
    names = [v for v in segment_map if "=" not in v]
    if len(names) > 1:
        raise click.UsageError("--segment NAME names one segment")
    mapping = [v for v in segment_map if "=" in v]
    segment = names[0] if names else (mapping[0].split("=")[0] if len(mapping) == 1 else None)
    click.echo(allan_file(file, segment, output, whole, mapping).to_text())
