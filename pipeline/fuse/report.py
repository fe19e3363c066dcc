"""What ``armtrack fuse`` tells of a run: per segment its samples, mode, epsilon peaks and field."""

from __future__ import annotations

from dataclasses import dataclass, field

from armtrack.pipeline.fuse.magnetometer import FieldDecision


@dataclass
class FuseReport:
    """Per segment: samples, mode, peak |epsilon| (g), and ``magnetometer``: whether its field was
    used and why (absent for a segment without one); warnings: one line each (the magnetometer's)."""

    segments: dict[str, dict] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_text(self) -> str:
        lines = []
        for seg, d in self.segments.items():
            lines.append(
                f"{seg}: {d['samples']} samples, {d['mode']}; peak |epsilon| raw {d['eps_raw_peak_g']:.3f} g"
                + (f", compensated {d['eps_comp_peak_g']:.3f} g" if d.get("eps_comp_peak_g") is not None else "")
                + (f"; magnetometer {d['magnetometer']}" if d.get("magnetometer") else "")
            )
        unused = [seg for seg, d in self.segments.items() if d.get("magnetometer_used") is False]
        if unused:
            lines.append(f"fused without the magnetometer: {len(unused)} of {len(self.segments)} segments "
                         f"({', '.join(unused)})")
        lines += [f"Warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def add_decisions(self, decisions: dict[str, FieldDecision]) -> None:
        for seg, d in decisions.items():
            self.segments[seg]["magnetometer_used"] = d.used
            self.segments[seg]["magnetometer"] = f"{'used' if d.used else 'not used'} ({d.reason})"
            line = d.warning()
            if line:
                self.warnings.append(line)
