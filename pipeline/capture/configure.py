"""``capture --configure``: the device's output rate and content set over its port, and said.

WitMotion: register writes (unlock, output content, output rate, save); the device sends no
acknowledgement. x-IMU3: JSON write-setting commands and ``apply``; the device acknowledges each
write with the setting's new value, which capture reads from the stream and reports. armtrack's
modules and CSV devices have nothing to configure over the wire.
"""

from __future__ import annotations

from armtrack.device import witmotion, ximu3
from armtrack.errors import ArmtrackError
from armtrack.formats.wire.protocols import canonical


def configure_bytes(protocol: str, rate_hz: float | None) -> tuple[bytes, list[str]]:
    """What to send to a device of ``protocol`` for ``rate_hz``, and what it sets."""
    name = canonical(protocol)
    if name == "witmotion":
        return witmotion.configure_commands(rate_hz or witmotion.DEFAULT_RATE_HZ)
    if name == "ximu3":
        commands, said = ximu3.configure_commands(rate_hz or ximu3.DEFAULT_RATE_HZ)
        return b"".join(c.encode() + b"\r\n" for c in commands), said
    raise ArmtrackError(f"--configure: --protocol {name} has nothing to configure over the wire (the device sends "
                        f"what its firmware sends); --configure serves --protocol witmotion and ximu3")


def acknowledged(commands: list[dict], sent: bytes) -> str:
    """What the x-IMU3 acknowledged of the settings sent (its replies are the settings' new values)."""
    import json

    wanted = {}
    for line in sent.decode().splitlines():
        wanted.update(json.loads(line))
    wanted.pop("apply", None)
    got = {k: v for c in commands for k, v in c.items() if k in wanted}
    if not got:
        return "no acknowledgement came: check that the device is an x-IMU3 and that it receives on this port"
    said = ", ".join(f"{k} = {v}" for k, v in got.items())
    missing = [k for k in wanted if k not in got]
    return f"acknowledged: {said}" + (f"; not acknowledged: {', '.join(missing)}" if missing else "")
