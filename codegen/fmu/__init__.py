"""The car as an FMI 2.0 co-simulation FMU, from the generated C of a registry step Function.

``build_fmu("car.fmu", "car_step", car)`` writes a source FMU with its compiled binary:
``modelDescription.xml``, ``sources/`` (CasADi's generated C of the registry Functions, the FMI
glue written from the template ``fmi2_glue.c`` beside this file, and ``mphub_fmi2.h``) and
``binaries/linux64/<model identifier>.so``. The physics is the generated code; the glue holds
the FMI state machine, the fixed 250 Hz stepping, the saved states and the checks.

* ``codegen.fmu.layout``: the variables (value references, names, units, ranges, start values);
* ``codegen.fmu.description``: ``modelDescription.xml``;
* ``codegen.fmu.package``: the sources, the compiled binary and the ``.fmu`` archive.
"""
from .description import model_description
from .layout import FMU_FUNCTIONS, Layout, Variable, fmu_layout
from .package import MODEL_IDENTIFIERS, FmuFiles, build_fmu, compile_binary, fmu_files, platform_folder

__all__ = ["build_fmu", "fmu_files", "fmu_layout", "compile_binary", "model_description",
           "platform_folder", "FmuFiles", "Layout", "Variable", "FMU_FUNCTIONS", "MODEL_IDENTIFIERS"]
