"""Calibration from measured poses: measurements, the fit, registration of the measurement
frame, simulation, compensation, calibration.json and the HTML report.

The public functions are importable from this package (``from symcal import calibration``);
each is loaded from its module on first use, so that importing :mod:`symcal.calibration.settings`
(the bounds the command line's parser needs) stays light.
"""

_PUBLIC = {
    "core": ("Calibration", "MachineState", "Measurements", "calibrate", "calibrate_measurements", "calibration_seed",
             "compensate", "data_seed", "format_calibration", "format_result", "load_calibration",
             "simulate_measurements", "spec_fingerprint", "write_json"),
    "serial": ("calibrate_serial", "format_serial_calibration", "robot_fingerprint", "simulate_serial"),
}
_HOME = {name: module for module, names in _PUBLIC.items() for name in names}

__all__ = sorted(_HOME)


def __getattr__(name):
    if name in _HOME:
        import importlib

        return getattr(importlib.import_module(f"symcal.calibration.{_HOME[name]}"), name)
    raise AttributeError(f"module 'symcal.calibration' has no attribute {name!r}")
