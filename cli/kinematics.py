"""``armtrack kinematics``: elbow and wrist positions, joint angles and /tf from fused orientations."""

import click

from armtrack.cli.batch import batch_options, run_files
from armtrack.cli.options import FINITE, RECORDING, FiniteFloat, segment_option
from armtrack.pipeline.kinematics import ALIGN, JOINT_FITS


@click.command("kinematics")
@click.argument("files", nargs=-1, required=True, type=RECORDING)
@click.option("-o", "--output", required=True, type=click.Path(allow_dash=True),
              help="Output MCAP file (- for stdout); a folder for several inputs.")
@batch_options("Files")
@click.option("--arm", "arm_file", type=click.Path(dir_okay=False), help="arm.json (default: the file's attachment).")
@click.option("--upper-arm-length", type=FINITE, help="Shoulder to elbow, m (overrides arm.json).")
@click.option("--forearm-length", type=FINITE, help="Elbow to wrist, m (overrides arm.json).")
@click.option("--align", "align_pose", type=click.Choice(ALIGN), default="auto", show_default=True,
              help="Align the sensors to their segments: from the joint's motion alone (motion: no pose, any "
                   "mounts), from a still pose (npose, tpose) and the elbow's motion, or not (none: arm.json's "
                   "mounts). auto: none where there is an arm.json, else motion.")
@click.option("--joint", type=click.Choice(JOINT_FITS), default="auto", show_default=True,
              help="With --align motion: the joint to fit (auto: a hinge or a two-axis elbow, as the motion shows).")
@click.option("--pose-at", type=FiniteFloat(0), metavar="S",
              help="When the pose starts, s (default: the first still stretch).")
@click.option("--no-axes", is_flag=True, help="Align from the pose alone, without fitting the elbow's axes.")
@click.option("--heading", type=FINITE, metavar="DEG", help="The subject's heading, deg (0: facing magnetic north).")
@click.option("--elbow-constraint", is_flag=True,
              help="The forearm through the joint (the joint filter: no magnetometer needed between the segments).")
@click.option("--arm-out", type=click.Path(dir_okay=False), help="Also write the arm.json used (with the alignment).")
@click.option("--csv", "csv_file", type=click.Path(dir_okay=False), help="Also write positions and angles (deg) as CSV.")
@click.option("--sto", "sto_file", type=click.Path(dir_okay=False), help="Also write the joint angles as OpenSim .sto.")
@click.option("--trc", "trc_file", type=click.Path(dir_okay=False), help="Also write shoulder, elbow and wrist as .trc.")
@segment_option
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(files, output, jobs, scheduler, skip_existing, arm_file, upper_arm_length, forearm_length, align_pose,
            pose_at, joint, no_axes, heading, elbow_constraint, arm_out, csv_file, sto_file, trc_file, segment_map, quiet) -> None:
    """Elbow and wrist positions, joint angles and /tf from the fused orientations (paper eqs 3-4).

    \b
    Example:
      armtrack simulate --motion alignment+fast --seed 1 -o sim.mcap
      armtrack fuse sim.mcap --cal truth_calibration.json -o fused.mcap
      armtrack kinematics fused.mcap --align npose --arm-out arm.json -o arm.mcap
      armtrack kinematics fused.mcap --align motion --elbow-constraint -o arm.mcap
    """
    options = dict(arm_file=arm_file, upper_arm_length=upper_arm_length, forearm_length=forearm_length,
                   align_pose=align_pose, pose_at=pose_at, fit_axes=not no_axes, heading_deg=heading,
                   elbow_constraint=elbow_constraint, joint=joint, segment_map=segment_map)
    run_files("kinematics", files, output, options, jobs=jobs, scheduler=scheduler, skip_existing=skip_existing,
              quiet=quiet, here={"arm_out": arm_out, "csv": csv_file, "sto": sto_file, "trc": trc_file})
