"""``modelDescription.xml`` (FMI 2.0, co-simulation) of an FMU layout."""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from .layout import Layout, Variable

__all__ = ["model_description", "UNITS", "fmi_unit"]

UNITS = {
    "-": {}, "m": {"m": 1}, "rad": {"rad": 1}, "m/s": {"m": 1, "s": -1}, "rad/s": {"rad": 1, "s": -1},
    "m/s^2": {"m": 1, "s": -2}, "kg": {"kg": 1}, "kg m^2": {"kg": 1, "m": 2}, "1/rad": {"rad": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "kg/m^3": {"kg": 1, "m": -3}, "m^2": {"m": 2},
    "W": {"kg": 1, "m": 2, "s": -3}, "N/s": {"kg": 1, "m": 1, "s": -3}, "N m^2": {"kg": 1, "m": 3, "s": -2},
    "kg/m": {"kg": 1, "m": -1},
}
"""The SI units the variables use, by the name the project writes them with, as FMI base-unit
exponents (an unknown unit is refused, so a new field's unit gets a definition here)."""

_CAUSALITY = {"state": ("output", "continuous", "calculated"), "input": ("input", "continuous", None),
              "parameter": ("parameter", "tunable", "exact"), "initial": ("parameter", "fixed", "exact"),
              "derived": ("output", "continuous", "calculated")}

LOG_CATEGORIES = {"logStatusError": "errors: a refused call, with what is wrong (always logged)",
                  "logCalls": "a trace of the calls (set values, steps, saved and restored states)"}


def fmi_unit(unit: str) -> str:
    """The unit's name in modelDescription.xml (``1`` for a dimensionless quantity)."""
    if unit not in UNITS:
        raise ValueError(f"no FMI unit definition for {unit!r}; add it to codegen.fmu.description.UNITS")
    return "1" if unit == "-" else unit


def _number(v: float) -> str:
    if math.isinf(v):
        return "INF" if v > 0 else "-INF"
    return repr(float(v))


def _variable(parent: ET.Element, v: Variable) -> None:
    causality, variability, initial = _CAUSALITY[v.kind]
    attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
             "causality": causality, "variability": variability}
    if initial:
        attrs["initial"] = initial
    sv = ET.SubElement(parent, "ScalarVariable", attrs)
    real = {"unit": fmi_unit(v.unit)}
    if v.declared_min is not None:
        real["min"] = _number(v.declared_min)
    if v.declared_max is not None:
        real["max"] = _number(v.declared_max)
    if v.kind in ("input", "parameter", "initial"):
        real["start"] = _number(v.start)
    ET.SubElement(sv, "Real", real)


def model_description(layout: Layout, model_identifier: str, model_name: str, guid: str, description: str,
                      source_files: list[str], version: str) -> str:
    """The text of ``modelDescription.xml``."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model_name, "guid": guid, "description": description,
        "generationTool": f"mphub-sym {version} (codegen.fmu)", "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model_identifier, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "false", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "false"})
    files = ET.SubElement(cs, "SourceFiles")
    for name in source_files:
        ET.SubElement(files, "File", {"name": name})
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in sorted({v.unit for v in layout.variables}, key=fmi_unit):
        u = ET.SubElement(units, "Unit", {"name": fmi_unit(unit)})
        ET.SubElement(u, "BaseUnit", {k: str(e) for k, e in UNITS[unit].items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES.items():
        ET.SubElement(cats, "Category", {"name": name, "description": text})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": "10.0", "stepSize": repr(layout.dt)})
    mv = ET.SubElement(root, "ModelVariables")
    for v in layout.variables:
        _variable(mv, v)
    structure = ET.SubElement(root, "ModelStructure")
    index = {v.vr: k + 1 for k, v in enumerate(layout.variables)}   # 1-based position in ModelVariables
    inputs = " ".join(str(index[v.vr]) for v in layout.variables if v.kind == "input")
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for v in layout.variables:
        if v.kind == "state":      # no direct feedthrough: the state moves only in fmi2DoStep
            ET.SubElement(outputs, "Unknown", {"index": str(index[v.vr]), "dependencies": ""})
        elif v.kind == "derived":  # diagnostics depend on the inputs at once
            ET.SubElement(outputs, "Unknown", {"index": str(index[v.vr]), "dependencies": inputs})
    for v in layout.variables:
        if v.kind in ("state", "derived"):
            ET.SubElement(initial, "Unknown", {"index": str(index[v.vr])})
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
