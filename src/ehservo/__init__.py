"""ehservo: position control of electro-hydraulic valve-controlled cylinders.

Design, tune and verify sliding mode (SMC) and dynamic soft variable structure
(DSVSC) position controllers for a servo-valve-controlled cylinder, following
Gao, Zhang, Zheng & Zhao, *Machines* 2023, 11(6), 623, with the corrections of
``docs/spec.md``. SI units everywhere inside.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ehservo")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
