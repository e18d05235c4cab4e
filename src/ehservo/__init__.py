"""ehservo: position control of electro-hydraulic valve-controlled cylinders.

Design, tune and verify sliding mode (SMC) and dynamic soft variable structure
(DSVSC) position controllers for a servo-valve-controlled cylinder, following
Gao, Zhang, Zheng & Zhao, *Machines* 2023, 11(6), 623, with the corrections of
``docs/equations.md``. SI units everywhere inside.
"""

from importlib.metadata import PackageNotFoundError, version

from ehservo.core import cache as _cache

# compiled kernels are cached in a folder keyed by the hash of their sources (core/cache.py)
_cache.configure()

try:
    __version__ = version("ehservo")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

#: the curated top-level API: name -> module (imported on first use, so that ``import ehservo``
#: and the command line's start-up stay light)
_API = {
    "SystemParameters": "ehservo.model", "Linear3Plant": "ehservo.model", "Linear5Plant": "ehservo.model",
    "BenchPlant": "ehservo.model", "BenchParameters": "ehservo.model",
    "PID": "ehservo.control", "SMC": "ehservo.control", "DSVSC": "ehservo.control",
    "make_controller": "ehservo.control",
    "Step": "ehservo.sim", "Sine": "ehservo.sim", "Daq": "ehservo.sim", "Observer": "ehservo.sim",
    "simulate": "ehservo.sim", "simulate_batch": "ehservo.sim",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'ehservo' has no attribute {name!r}")
