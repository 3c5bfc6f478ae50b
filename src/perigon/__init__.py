"""perigon: kinematic calibration of industrial robots by the Perigon Error Close (PEC) method.

Li, Zhang, Fang, Zhai, "Calibration Method for Industrial Robots Based on the Principle of Perigon
Error Close", IEEE Access 10 (2022). Files hold mm and degrees; the code works in mm and radians.
"""
__version__ = "0.1.0"

#: the Python API (perigon.api, docs/api.md): imported on first use, so that `import perigon` and the
#: command line stay fast
__all__ = ["load_robot", "simulate", "plan_session", "load_session", "calibrate_session", "load_tracker",
           "validate_model", "write_report", "__version__"]


def __getattr__(name: str):
    if name in __all__ and name != "__version__":
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'perigon' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
