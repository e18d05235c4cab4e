"""ehservo's models and controllers outside ehservo: C99 sources and FMI 2.0 FMUs (docs/fmi.md).

``ehservo.export.csource``
    the C of the compiled kernels (templates ``templates/ehs_kernels.h``, ``ehs_plant.h``,
    hand-written in the numba code's operation order) and the offsets of the packed arrays,
    generated from ehservo's layouts (``layout_header``);
``ehservo.export.controller``
    ``export_controller``: a controller with its state source and DAQ as C99
    (``ehservo_controller.h``), golden vectors recorded from ehservo and a Makefile that checks them;
``ehservo.export.fmu``
    ``export_plant_fmu`` / ``export_controller_fmu``: FMI 2.0 co-simulation FMUs (C sources plus a
    linux64 binary), validated with fmpy;
``ehservo.export.fmu_plant``
    ``FmuPlant``: any co-simulation FMU as a plant of a closed loop, stepped through fmpy.

The C in the templates and the numba kernels are one design written twice; the tests in
``tests/test_export_kernels.py`` compile the C and compare it with the kernels bit for bit on
random inputs (hypothesis), so any drift between them fails.
"""

from ehservo.export.build import CompilerMissing, find_compiler

__all__ = ["CompilerMissing", "find_compiler"]
