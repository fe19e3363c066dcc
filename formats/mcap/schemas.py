"""The ``ros2msg`` definitions armtrack writes, standard ROS 2 types and ``armtrack_msgs``.

Texts follow the ROS 2 ``.msg`` files (comments dropped), so Foxglove, PlotJuggler and
``ros2 bag`` recognise the standard types by name. :func:`schema_text` assembles a type's
full MCAP schema: its own definition, then each dependency after a separator line.
"""

from __future__ import annotations

import functools

import numpy as np

from armtrack.formats.errors import UnknownSchemaError
from armtrack.formats.mcap.ros2msg import (
    MessageDef,
    normalize_type_name,
    parse_message_text,
    parse_schema,
)

_SEPARATOR = "=" * 80

DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/msg/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/msg/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
    ),
    "geometry_msgs/msg/Vector3Stamped": "std_msgs/Header header\nVector3 vector\n",
    "geometry_msgs/msg/PointStamped": "std_msgs/Header header\nPoint point\n",
    "geometry_msgs/msg/QuaternionStamped": "std_msgs/Header header\nQuaternion quaternion\n",
    "sensor_msgs/msg/Imu": (
        "std_msgs/Header header\n"
        "geometry_msgs/Quaternion orientation\n"
        "float64[9] orientation_covariance\n"
        "geometry_msgs/Vector3 angular_velocity\n"
        "float64[9] angular_velocity_covariance\n"
        "geometry_msgs/Vector3 linear_acceleration\n"
        "float64[9] linear_acceleration_covariance\n"
    ),
    "sensor_msgs/msg/MagneticField": (
        "std_msgs/Header header\n"
        "geometry_msgs/Vector3 magnetic_field\n"
        "float64[9] magnetic_field_covariance\n"
    ),
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\n"
        "string[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
    ),
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    # references that motion capture publishes (armtrack evaluate --truth), as in ROS 2 Humble
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/msg/PoseWithCovariance": "Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/msg/PoseWithCovarianceStamped": "std_msgs/Header header\nPoseWithCovariance pose\n",
    "geometry_msgs/msg/Twist": "Vector3 linear\nVector3 angular\n",
    "geometry_msgs/msg/TwistWithCovariance": "Twist twist\nfloat64[36] covariance\n",
    "nav_msgs/msg/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
    ),
    # visualization_msgs/Marker as in ROS 2 Humble and later (the arm as a line strip in Foxglove)
    "builtin_interfaces/msg/Duration": "int32 sec\nuint32 nanosec\n",
    "geometry_msgs/msg/Pose": "Point position\nQuaternion orientation\n",
    "std_msgs/msg/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    "sensor_msgs/msg/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "visualization_msgs/msg/UVCoordinate": "float32 u\nfloat32 v\n",
    "visualization_msgs/msg/MeshFile": "string filename\nuint8[] data\n",
    "visualization_msgs/msg/Marker": (
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\nint32 LINE_LIST=5\n"
        "int32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\n"
        "int32 TRIANGLE_LIST=11\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\n"
        "geometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\n"
        "bool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\n"
        "sensor_msgs/CompressedImage texture\nUVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\n"
        "MeshFile mesh_file\nbool mesh_use_embedded_materials\n"
    ),
    "rcl_interfaces/msg/Log": (
        "byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n"
        "builtin_interfaces/Time stamp\n"
        "uint8 level\nstring name\nstring msg\nstring file\nstring function\nuint32 line\n"
    ),
    # armtrack's own types: what no standard type carries.
    "armtrack_msgs/msg/BoolStamped": (
        "# A flag per sample, e.g. the BROAD benchmark's movement mask.\n"
        "std_msgs/Header header\nbool data\n"
    ),
    # Per-sample diagnostics of the filter, in float32, which holds the sensors' precision: the
    # specific force as fused is the IMU topic's (calibrated with the calibration.json that
    # travels with the file), and is not repeated here.
    "armtrack_msgs/msg/Fusion": (
        "# Per-sample diagnostics of armtrack's error-state Kalman filter.\n"
        "std_msgs/Header header\n"
        "float32 epsilon_raw          # |a| - g of the specific force as fused, m/s^2 (eq. 16)\n"
        "float32 epsilon_compensated  # |a| - g after lever-arm compensation, m/s^2 (NaN without)\n"
        "float32[3] gyro_bias         # estimated gyro bias, rad/s, sensor frame\n"
        "float32[3] innovation        # tilt (2) and heading (rad) residuals, NaN where unused\n"
        "float32 nis                  # normalised innovation squared\n"
        "uint8 flags                  # bit 0 tilt update, 1 heading update, 2 field gated, 3 saturated, "
        "4 reset, 5 rest, 6 new field\n"
        "float32[3] specific_force_compensated  # after lever-arm compensation (eqs. 11, 15), m/s^2 (NaN without)\n"
    ),
}


def no_orientation_covariance(n: int):
    """sensor_msgs/Imu ``orientation_covariance`` (n, 9) for raw data: element 0 = -1 says
    'no orientation estimate' (the message's own convention)."""
    cov = np.zeros((n, 9))
    cov[:, 0] = -1.0
    return cov


def _dependencies(name: str, seen: list[str]) -> None:
    for field in parse_message_text(name, DEFINITIONS[name]).fields:
        if field.is_primitive or field.is_string or field.type in seen:
            continue
        seen.append(field.type)
        _dependencies(field.type, seen)


def schema_text(type_name: str) -> str:
    """The full MCAP ``ros2msg`` schema text of a known type."""
    name = normalize_type_name(type_name)
    if name not in DEFINITIONS:
        raise UnknownSchemaError(f"armtrack has no definition for message type {type_name}")
    deps: list[str] = []
    _dependencies(name, deps)
    parts = [DEFINITIONS[name].rstrip("\n")]
    for dep in deps:
        short = dep.replace("/msg/", "/")
        parts.append(f"{_SEPARATOR}\nMSG: {short}\n{DEFINITIONS[dep].rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


@functools.cache
def message_defs(type_name: str) -> dict[str, MessageDef]:
    """Parsed definitions of a known type and its dependencies (parsed once per type: the
    definitions are fixed, and a writer asks for them with every block; do not change the dict)."""
    return parse_schema(type_name, schema_text(type_name))
