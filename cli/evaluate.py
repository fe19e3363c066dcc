"""``armtrack evaluate``: orientation error against the reference."""

import click

from armtrack.cli.options import RECORDING, segment_option, truth_option
from armtrack.pipeline.evaluate import evaluate_file


@click.command("evaluate")
@click.argument("file", type=RECORDING)
@truth_option
@segment_option
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
def command(file: str, truth, segment_map, as_json: bool) -> None:
    """Total, heading and inclination RMSE (BROAD metric) of every orientation topic.

    The error is e = q_est (x) q_true^-1 in the world frame; RMSE over the movement samples
    where the file has /truth/<segment>/movement. With --truth, a motion-capture topic is the
    reference: its time offset, its world's rotation and the marker body's rotation to the
    sensor are estimated and printed first.

    \b
    Example:
      armtrack fuse trial.mcap -o fused.mcap && armtrack evaluate fused.mcap
      armtrack fuse bag/ -o fused.mcap && armtrack evaluate fused.mcap --truth imu=/mocap/imu_pose
    """
    ev = evaluate_file(file, truth, segment_map)
    click.echo(ev.to_json() if as_json else ev.to_text())
