"""Options that several stages share, defined once so that they read the same everywhere."""

import math

import click

#: one recording: an MCAP file, - for stdin, or a ROS 2 bag (a folder, or a .db3 file)
RECORDING = click.Path(allow_dash=True)

segment_option = click.option(
    "--segment", "segment_map", multiple=True, metavar="NAME=IMU_TOPIC[,MAG_TOPIC]",
    help="Which topics are a segment's sensors, e.g. upper_arm=/imu1/data_raw,/imu1/mag (repeat per "
         "segment; NAME=IMU_TOPIC, for none). Default: armtrack's own names, the mapping an earlier stage "
         "used, or each Imu topic with the MagneticField topic of its namespace.")

truth_option = click.option(
    "--truth", multiple=True, metavar="SEGMENT=TOPIC",
    help="A motion-capture reference for a segment: PoseStamped, TransformStamped, QuaternionStamped or "
         "Odometry, e.g. imu=/mocap/imu_pose, or from /tf by child frame, imu=/tf:imu_body (repeatable). "
         "Its time offset and frame rotations are estimated from the data.")


class _Finite:
    """Refuses what click's float takes but no option here means: "nan", "inf"."""

    def convert(self, value, param, ctx):
        x = super().convert(value, param, ctx)
        if not math.isfinite(x):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return x


class FiniteFloat(_Finite, click.FloatRange):
    """A finite float within click.FloatRange's bounds (at least one of them: :data:`FINITE` is
    the option without any)."""

    name = "float"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.min is None and self.max is None:
            raise TypeError("FiniteFloat needs a bound; FINITE is the finite float without one")


class _FiniteAny(_Finite, click.types.FloatParamType):
    pass


#: a finite float, anything else refused
FINITE = _FiniteAny()
