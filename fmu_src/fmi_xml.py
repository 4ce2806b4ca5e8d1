"""modelDescription additions pythonfmu does not write: units, bounds and InitialUnknowns.

Shared by the FMU adapters (bundled next to them):

* `add_units(root, used, exponents)` inserts <UnitDefinitions> after <CoSimulation>; a unit
  with SI base-unit exponents gets a <BaseUnit>, a unit without (``exponents[name] is None``)
  is declared by name only, as FMI 2.0 allows: a tangent unit (see `tangent_unit`) or a unit
  with non-integer exponents such as m3/(s.Pa0.5);
* `tangent_unit(unit)` is the unit of a directional derivative, "<unit>/design_unit": its
  dimension is the signal's divided by the unit of the direction, which the host chooses
  (seed[i,j] of the mechanism, parameter_seed[i] of the hydraulics), so it has no base units;
* `set_bounds(root, bounds)` writes min/max of Real and Integer variables;
* `add_initial_unknowns(root, variables)` lists every output under ModelStructure/InitialUnknowns.
"""
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality

BASE_UNITS = ("kg", "m", "s", "K")
DESIGN_UNIT = "design_unit"


def tangent_unit(unit):
    """'N' -> 'N/design_unit'; a dimensionless signal -> '1/design_unit'."""
    return f"{unit or '1'}/{DESIGN_UNIT}"


def add_units(root, used, exponents):
    """`exponents[unit]`: base-unit exponents in the order of BASE_UNITS (shorter tuples allowed), or None."""
    units = Element("UnitDefinitions")
    for name in sorted(used):
        unit = SubElement(units, "Unit", name=name)
        if exponents.get(name) is not None:
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in zip(BASE_UNITS, exponents[name]) if e})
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
