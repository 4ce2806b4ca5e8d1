"""modelDescription additions pythonfmu does not write: UnitDefinitions and InitialUnknowns.

Shared by the FMU adapters (bundled next to them): `add_units(root, used, exponents)` inserts
<UnitDefinitions> after <CoSimulation> with the SI base-unit exponents of each used unit;
`add_initial_unknowns(root, variables)` lists every output under ModelStructure/InitialUnknowns.
"""
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality

BASE_UNITS = ("kg", "m", "s", "K")


def add_units(root, used, exponents):
    """`exponents[unit]` = base-unit exponents in the order of BASE_UNITS (shorter tuples allowed)."""
    units = Element("UnitDefinitions")
    for name in sorted(used):
        SubElement(SubElement(units, "Unit", name=name), "BaseUnit",
                   {k: str(e) for k, e in zip(BASE_UNITS, exponents[name]) if e})
    root.insert(list(root).index(root.find("CoSimulation")) + 1, units)


def add_initial_unknowns(root, variables):
    initial = SubElement(root.find("ModelStructure"), "InitialUnknowns")
    for i, v in enumerate(variables):
        if v.causality == Fmi2Causality.output:
            SubElement(initial, "Unknown", index=str(i + 1))
