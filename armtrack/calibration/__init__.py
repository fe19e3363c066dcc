"""Sensor calibration: gyro bias, accelerometer and magnetometer models fitted from recordings, and cal.json.

:func:`fit_module` fits every sensor of one module in the order the fits need each other;
:func:`load_calibration` and :func:`apply_sensor` read cal.json and apply it.
"""

from armtrack.calibration.fit import CalibrationSettings, ModuleData, fit_module
from armtrack.calibration.cal_json import apply_sensor, load_calibration, segment_block, validate_calibration
from armtrack.calibration.static_intervals import StaticDetectorSettings, StaticIntervals, static_intervals
from armtrack.calibration.allan import AllanDeviation, allan_deviation

__all__ = [
    "CalibrationSettings", "ModuleData", "fit_module", "apply_sensor", "load_calibration",
    "segment_block", "validate_calibration", "StaticDetectorSettings", "StaticIntervals",
    "static_intervals", "AllanDeviation", "allan_deviation",
]
