"""WitMotion WT901 / HWT905 class sensors: what the device is, by WitMotion's "standard
communication protocol" (the WT901 and HWT905-TTL datasheets, v20-07xx, and the WIT Standard
Communication Protocol page of WitMotion's SDK documentation).

The device sends 11-byte packets, ``0x55 TYPE D0..D7 SUM``, one packet per quantity per output
period, in increasing TYPE order (0x50 time, 0x51 acceleration, 0x52 angular rate, 0x53 angles,
0x54 magnetic field, ...). D0..D7 are four little-endian int16 (the time packet: bytes).
SUM is the low byte of the sum of the ten bytes before it. The scales (datasheet formulas):

- acceleration: count / 32768 * 16 g;
- angular rate: count / 32768 * 2000 deg/s;
- angles (roll, pitch, yaw): count / 32768 * 180 deg;
- magnetic field: counts, no unit stated for the serial protocol (kept as recorded, a relative
  unit, as the fusion needs only the field's direction and relative strength);
- the fourth int16 of 0x51..0x54: temperature, count / 100 degC.

Configuration is a 5-byte write ``0xFF 0xAA ADDR LO HI``: unlock (``FF AA 69 88 B5``, valid for
10 s), then the registers, then save (``FF AA 00 00 00``). The device does not acknowledge writes.
"""

from __future__ import annotations

from armtrack.errors import ArmtrackError
from armtrack.units import DEG, STANDARD_GRAVITY

HEADER = 0x55
PACKET_SIZE = 11
#: packet types
TIME, ACCELERATION, ANGULAR_RATE, ANGLES, MAGNETIC = 0x50, 0x51, 0x52, 0x53, 0x54
#: the types of the standard protocol (0x50 time ... 0x5A GPS accuracy): a packet of another type is damage
KNOWN_TYPES = tuple(range(0x50, 0x5B))

FULL_SCALE = 32768.0
ACC_RANGE = 16.0 * STANDARD_GRAVITY  # m/s^2
GYRO_RANGE = 2000.0 * DEG  # rad/s
ANGLE_RANGE = 180.0 * DEG  # rad
ACC_LSB = ACC_RANGE / FULL_SCALE  # m/s^2 per count
GYRO_LSB = GYRO_RANGE / FULL_SCALE  # rad/s per count
MAG_LSB = 1.0  # counts kept as recorded (relative)
TEMPERATURE_LSB = 0.01  # degC per count

#: the factory default output rate, Hz
DEFAULT_RATE_HZ = 10.0

# registers (WIT standard protocol register table)
REG_SAVE, REG_RSW, REG_RRATE, REG_BAUD = 0x00, 0x02, 0x03, 0x04
UNLOCK = bytes([0xFF, 0xAA, 0x69, 0x88, 0xB5])
SAVE = bytes([0xFF, 0xAA, REG_SAVE, 0x00, 0x00])
#: RRATE codes, Hz -> register value (the datasheets' return-rate table)
RATE_CODES = {0.2: 0x01, 0.5: 0x02, 1.0: 0x03, 2.0: 0x04, 5.0: 0x05, 10.0: 0x06, 20.0: 0x07, 50.0: 0x08,
              100.0: 0x09, 125.0: 0x0A, 200.0: 0x0B}
#: RSW bits: bit (type - 0x50) set = that packet is sent
RSW_OUTPUTS = {TIME: "time", ACCELERATION: "acceleration", ANGULAR_RATE: "angular rate", ANGLES: "angles",
               MAGNETIC: "magnetic field"}
#: what --configure asks for: the packets capture records, and the angles (the device's own estimate)
CONFIGURED_OUTPUTS = (ACCELERATION, ANGULAR_RATE, ANGLES, MAGNETIC)


def write_register(address: int, value: int) -> bytes:
    """The 5-byte register write ``FF AA ADDR LO HI``."""
    return bytes([0xFF, 0xAA, address & 0xFF, value & 0xFF, (value >> 8) & 0xFF])


def configure_commands(rate_hz: float) -> tuple[bytes, list[str]]:
    """The bytes that set the output rate and content, and what they set (for the user)."""
    code = RATE_CODES.get(float(rate_hz))
    if code is None:
        rates = ", ".join(f"{r:g}" for r in RATE_CODES)
        raise ArmtrackError(f"a WitMotion sensor has no output rate of {rate_hz:g} Hz; rates: {rates} Hz")
    rsw = sum(1 << (t - TIME) for t in CONFIGURED_OUTPUTS)
    data = UNLOCK + write_register(REG_RSW, rsw) + write_register(REG_RRATE, code) + SAVE
    said = [f"outputs {', '.join(f'{RSW_OUTPUTS[t]} (0x{t:02X})' for t in CONFIGURED_OUTPUTS)} (RSW = 0x{rsw:04X})",
            f"rate {rate_hz:g} Hz (RRATE = 0x{code:02X})",
            "saved (FF AA 00 00 00); WitMotion sensors do not acknowledge writes, and some apply a new rate only "
            "after a power cycle"]
    return data, said
