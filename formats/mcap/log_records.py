"""``/armtrack/log`` messages (rcl_interfaces/msg/Log): what a stage noticed, with its time."""

from __future__ import annotations

#: rcl_interfaces/msg/Log levels
WARN = 30
ERROR = 40


def log_record(t_ns: int, msg: str, name: str, level: int = WARN) -> dict:
    """One Log message as the writer's ``write_messages`` takes it; ``name`` is the stage (armtrack.capture)."""
    t_ns = int(t_ns)
    return {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}, "level": level,
            "name": name, "msg": msg}
