"""x-io Technologies x-IMU3: what the device is, by the x-IMU3 User Manual (sections
"Communication protocol" and "Sample rates, message rates, and timestamps") and x-io's own API
(the ``ximu3`` package, x-IMU3-Software ``x-IMU3-API``).

Data messages end with LF (0x0A). ASCII: comma-separated, the first value one uppercase letter
(``I`` inertial, ``M`` magnetometer, ...), the second the timestamp in microseconds, then the
arguments, CR LF at the end. Binary: the first byte is 0x80 + that letter (0xC9 inertial, 0xCD
magnetometer), then the timestamp as uint64 and the arguments as float32, little-endian, then LF;
byte stuffing (SLIP with END = 0x0A: ESC 0xDB, ESC END 0xDC, ESC ESC 0xDD) keeps LF out of the
message. No checksum: a damaged message is one that does not parse, whose length is wrong or
whose escape sequence is invalid. Commands and their acknowledgements are JSON lines ``{"key":value}``.

Units: gyroscope deg/s, accelerometer g, magnetometer a.u. (1 a.u. = the ambient field during
the device's calibration, about 50 uT: kept as recorded, as ``import --preset x-imu3`` does).
The inertial sensors are sampled at 400 Hz; the inertial message rate is 400 Hz divided by the
setting ``inertial_message_rate_divisor``.
"""

from __future__ import annotations

import json

from armtrack.errors import ArmtrackError
from armtrack.units import DEG, STANDARD_GRAVITY

END, ESC, ESC_END, ESC_ESC = 0x0A, 0xDB, 0xDC, 0xDD
INERTIAL, MAGNETOMETER = ord("I"), ord("M")
BINARY = 0x80
#: the data messages by letter: how many float32 arguments each has (None: a string), as x-io's
#: decoder (ximu3 1.9.1) accepts them: a binary message has exactly these, an ASCII one at least
#: these (further values are ignored). Other first bytes are damage.
MESSAGE_ARGUMENTS = {"I": 6, "M": 3, "Q": 4, "R": 9, "A": 3, "L": 3, "E": 3, "H": 3, "T": 1, "B": 3, "W": 2, "O": 1,
                     "Y": 1, "C": None, "F": None, "N": None, "S": None, "U": None}
#: the receiver's buffer: a message longer than this is lost (x-IMU3 API)
MAX_MESSAGE = 4096

GYRO_UNIT = DEG  # rad/s per deg/s
ACC_UNIT = STANDARD_GRAVITY  # m/s^2 per g
MAG_UNIT = 1.0  # a.u., kept as recorded
INERTIAL_SAMPLE_RATE_HZ = 400.0
DEFAULT_RATE_HZ = INERTIAL_SAMPLE_RATE_HZ
#: a stamp further than this from both its neighbours (which agree) is a damaged one, us
MAX_STAMP_JUMP_US = 1_000_000


def configure_commands(rate_hz: float) -> tuple[list[str], list[str]]:
    """The JSON commands that set the inertial and magnetometer message rates, and what they set."""
    divisor = INERTIAL_SAMPLE_RATE_HZ / float(rate_hz)
    if rate_hz <= 0 or abs(divisor - round(divisor)) > 1e-9 or round(divisor) < 1:
        raise ArmtrackError(f"an x-IMU3 sends inertial messages at 400 Hz divided by a whole number; "
                            f"{rate_hz:g} Hz is not one (e.g. 400, 200, 100, 50 Hz)")
    settings = {"inertial_message_rate_divisor": int(round(divisor)), "magnetometer_message_rate_divisor": 1}
    commands = [json.dumps({k: v}, separators=(",", ":")) for k, v in settings.items()]
    commands.append(json.dumps({"apply": None}, separators=(",", ":")))
    said = [f"inertial messages at {rate_hz:g} Hz (inertial_message_rate_divisor = {settings['inertial_message_rate_divisor']})",
            "magnetometer messages at the magnetometer's sample rate (magnetometer_message_rate_divisor = 1)",
            "applied ({\"apply\":null}); not saved, as the device saves its settings when it shuts down"]
    return commands, said
