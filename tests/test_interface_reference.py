"""The committed interface reference (docs/interface/*.md) is what driver/interface_reference.py generates
from the modelDescription.xml of the FMUs built from this tree (driver/fmus.py: a build is reused only while
build.py's digest of the sources, the scene and the arguments is unchanged, so it is a fresh build's), and
that reference lists every variable of the FMU and every coupling input of the pair."""
import re

import pytest
from fmpy import read_model_description

from driver.interface_reference import FOLDER, REFERENCES, document

#: the FMU builds are shared with other modules' tests
pytestmark = pytest.mark.xdist_group('interface_reference')


@pytest.fixture(scope='module')
def fmus():
    return {r.stem: r.build() for r in REFERENCES}


@pytest.mark.parametrize('reference', REFERENCES, ids=lambda r: r.stem)
def test_committed_reference_is_the_one_generated_from_the_built_fmu(reference, fmus):
    committed = FOLDER / f'{reference.stem}.md'
    assert committed.is_file(), f"{committed} is missing: run python -m driver.interface_reference"
    assert committed.read_text() == document(reference, fmus[reference.stem]), (
        f"{committed} differs from the built FMU's modelDescription: run python -m driver.interface_reference")


def row_pattern(row):
    """The variable names a row stands for: `x[i]`, `x[e,i]`, `seed[i,3]` → x[<n>], x[<n>,<n>], seed[<n>,3]."""
    base, _, indices = row.partition('[')
    if not indices:
        return re.compile(re.escape(row))
    return re.compile(re.escape(base) + r'\[' + ','.join(r'\d+' if s.isalpha() else s for s in indices[:-1].split(','))
                      + r'\]')


@pytest.mark.parametrize('reference', REFERENCES, ids=lambda r: r.stem)
def test_reference_names_every_variable_and_connects_every_coupling_input(reference, fmus):
    """Each variable of the modelDescription is in a row of the variable table (an array row stands for its
    members); every input of the FMU is the end of a row of the connection table but the valve command and
    `actuator_force_rate[_tangent]`, the drift of the master's correction passes (driver.ssp.connections)."""
    text = document(reference, fmus[reference.stem])
    rows = [row_pattern(r) for r in re.findall(r'^\| `([^`]+)` \| (?:parameter|input|output|local) \|', text, re.M)]
    ends = set(re.findall(r'^\| \w+ \| `[^`]+` \| (\w+) \| `([^`]+)` \|$', text, re.M))
    component = 'hydraulics' if reference.scene is None else 'mechanism'
    variables = read_model_description(fmus[reference.stem]).modelVariables
    for v in variables:
        assert any(p.fullmatch(v.name) for p in rows), v.name
        if v.causality == 'input' and v.name != 'valve_command' and not v.name.startswith('actuator_force_rate'):
            assert (component, re.sub(r'\[\d+\]', '[i]', v.name)) in ends, v.name
    assert sum(v.causality == 'input' for v in variables) >= 5
