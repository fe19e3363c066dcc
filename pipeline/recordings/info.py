"""``armtrack info``: what a recording holds, and for a bag how the stages will map its sensors."""

from __future__ import annotations

import re

from armtrack.errors import ArmtrackError
from armtrack.formats.mcap.inspect import FileInfo, describe
from armtrack.pipeline.engine.segments import IMU, own_layout
from armtrack.pipeline.engine.stage_io import is_stdin, read_input


def info_file(source) -> FileInfo:
    """:func:`~armtrack.formats.mcap.inspect.describe`, with the segment mapping where the
    sensors are not under armtrack's own names (a ROS 2 bag): which topics, in which units."""
    info = describe(source)
    foreign = [t for t in info.topics if t.type_name == IMU and not re.fullmatch(r"/[^/]+/imu", t.topic)]
    if is_stdin(source) or not foreign:
        return info
    try:
        rec = read_input(source, (), required=False)
    except ArmtrackError as e:
        info.segments = [f"none: {e}"]
        return info
    if own_layout(rec.segments):
        return info
    for seg, s in sorted(rec.segments.items()):
        units = f"gyro {s.gyro_unit}, accel {s.accel_unit}" + (f", mag {s.mag_unit}" if s.mag else "")
        line = f"{seg} = {s.imu}" + (f" + {s.mag}" if s.mag else " (no magnetometer)") + f" ({units})"
        if s.device_orientation:
            line += "; the device's own orientation kept as /" + seg + "/orientation/device"
        info.segments.append(line)
    info.segments += [f"note: {n}" for n in rec.notes]
    return info
