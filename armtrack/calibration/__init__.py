"""Sensor calibration: gyro bias, accelerometer and magnetometer models fitted from recordings, and cal.json.

:func:`fit_module` fits every sensor of one module in the order the fits need each other;
:func:`load_calibration` and :func:`apply_sensor` read cal.json and apply it.

The fits' names are loaded when first used (PEP 562): a stage that only applies a cal.json
(``from armtrack.calibration.cal_json import apply_sensor``) does not import the fits and what
they need (scipy's optimisers, the fusion's kernels), about 0.6 s.
"""

from armtrack.calibration.cal_json import apply_sensor, load_calibration, segment_block, validate_calibration
from armtrack.calibration.static_intervals import StaticDetectorSettings, StaticIntervals, static_intervals
from armtrack.calibration.allan import AllanDeviation, allan_deviation

_FITS = ("CalibrationSettings", "ModuleData", "fit_module")

__all__ = [
    *_FITS, "apply_sensor", "load_calibration", "segment_block", "validate_calibration",
    "StaticDetectorSettings", "StaticIntervals", "static_intervals", "AllanDeviation", "allan_deviation",
]


def __getattr__(name: str):
    if name in _FITS:
        from armtrack.calibration import fit

        return getattr(fit, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_FITS))
