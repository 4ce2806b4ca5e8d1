"""modelDescription additions pythonfmu does not write: units, bounds and InitialUnknowns.

Shared by the FMU adapters (bundled next to them):

* `UNITS`: the SI base-unit exponents of every unit name the two FMUs use;
* `add_units(root, used)` inserts <UnitDefinitions> after <CoSimulation>; a unit with SI
  base-unit exponents in `UNITS` gets a <BaseUnit>, any other is declared by name only, as
  FMI 2.0 allows: a tangent unit (see `tangent_unit`) or a unit with non-integer exponents
  such as m3/(s.Pa0.5);
* `tangent_unit(unit)` is the unit of a directional derivative, "<unit>/design_unit": its
  dimension is the signal's divided by the unit of the direction, which the host chooses
  (seed[i,j] of the mechanism, parameter_seed[i] of the hydraulics), so it has no base units;
* `set_bounds(root, bounds)` writes min/max of Real and Integer variables;
* `add_initial_unknowns(root, variables)` lists every output under ModelStructure/InitialUnknowns.
"""
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality

BASE_UNITS = ("kg", "m", "s", "K")
#: exponents of BASE_UNITS of every unit name used by the FMUs; None: no integer exponents
UNITS = {
    "kg": (1, 0, 0, 0), "m": (0, 1, 0, 0), "s": (0, 0, 1, 0), "K": (0, 0, 0, 1), "1/s": (0, 0, -1, 0),
    "m/s": (0, 1, -1, 0), "N": (1, 1, -2, 0), "N/m": (1, 0, -2, 0), "N.s/m": (1, 0, -1, 0), "N.m": (1, 2, -2, 0),
    "Pa": (1, -1, -2, 0), "m3": (0, 3, 0, 0), "m3/s": (0, 3, -1, 0), "m3/(s.Pa)": (-1, 4, 1, 0),
    "m3/(s.Pa0.5)": None,
}
DESIGN_UNIT = "design_unit"


def tangent_unit(unit):
    """'N' -> 'N/design_unit'; a dimensionless signal -> '1/design_unit'."""
    return f"{unit or '1'}/{DESIGN_UNIT}"


def add_units(root, used):
    """<UnitDefinitions> of the unit names `used`, with their base-unit exponents from UNITS."""
    units = Element("UnitDefinitions")
    for name in sorted(used):
        unit = SubElement(units, "Unit", name=name)
        if UNITS.get(name) is not None:
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in zip(BASE_UNITS, UNITS[name]) if e})
    root.insert(list(root).index(root.find("CoSimulation")) + 1, units)


def set_bounds(root, bounds):
    """`bounds[name] = (min, max)`, None for an open side; written on the Real or Integer element."""
    for sv in root.find("ModelVariables"):
        lo, hi = bounds.get(sv.get("name"), (None, None))
        node = sv.find("Real") if sv.find("Real") is not None else sv.find("Integer")
        for key, v in (("min", lo), ("max", hi)):
            if v is not None:
                node.set(key, repr(v))


def add_initial_unknowns(root, variables):
    initial = SubElement(root.find("ModelStructure"), "InitialUnknowns")
    for i, v in enumerate(variables):
        if v.causality == Fmi2Causality.output:
            SubElement(initial, "Unknown", index=str(i + 1))
