"""The FMUs' interface reference, generated from the built modelDescription.xml: `python -m driver.interface_reference`.

For each FMU of `REFERENCES` (the hydraulic cylinder, and the mechanism built for the default
optimisation scene and for the small coupled scene) it builds the FMU (driver/fmus.py, cached by
content) and writes docs/interface/<file>.md: a table of every variable (name, causality,
variability, type, unit, start, range = the min/max attributes, description), and for the pair the
coupling connections a master must make to get the design gradients (driver.ssp.connections, the
connections of the exported SSP file).  FMI 2.0 has no arrays: the variables `name[i]`, `name[e,i]`
of one array are one row when their descriptions differ only in the indices (i: direction,
j: design variable, e: element).  `--check` writes nothing and exits 1 naming the files that differ
from a fresh build (tests/test_interface_reference.py runs it).
"""
import argparse
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

from driver.fmus import build_mechanism, build_pair

#: the checkout whose docs/ this generator writes (a development tool: an installed package has no docs/)
ROOT = Path(__file__).resolve().parent.parent
FOLDER = ROOT / 'docs' / 'interface'
#: index symbols of the arrays whose indices are not (element e, ..., direction i) of a `*_tangent` array
#: or (element e) of any other
INDEX_SYMBOLS = {'seed': ('i', 'j'), 'parameter_seed': ('i',)}
COLUMNS = ('name', 'causality', 'variability', 'type', 'unit', 'start', 'range', 'description')


@dataclass(frozen=True)
class Reference:
    """One generated file: `docs/interface/<stem>.md` for the FMU that `build()` returns."""
    stem: str
    title: str
    scene: str = None              # the mechanism's build scene (models/<scene>.toml); None: the hydraulics

    def build(self):
        if self.scene is None:
            return build_pair(ROOT / 'models' / 'lever_cylinder.toml')[0]
        return build_mechanism(ROOT / 'models' / f'{self.scene}.toml')


REFERENCES = (Reference('HydraulicCylinder', 'HydraulicCylinder'),
              Reference('FlexibleMechanism_tyrolean_weir', 'FlexibleMechanism built for tyrolean_weir '
                        '(the default build and `python -m driver optimize`)', 'tyrolean_weir'),
              Reference('FlexibleMechanism_lever_cylinder', 'FlexibleMechanism built for lever_cylinder '
                        '(`python -m driver cosim`)', 'lever_cylinder'))


def split_name(name):
    """('base', (indices...)) of `base[a,b]`, ('name', ()) of a scalar."""
    match = re.fullmatch(r'(.+)\[([\d,]+)\]', name)
    return (match[1], tuple(int(i) for i in match[2].split(','))) if match else (name, ())


def index_symbols(base, count):
    if base in INDEX_SYMBOLS:
        return INDEX_SYMBOLS[base]
    if base.endswith('_tangent'):
        return ('e',) * (count - 1) + ('i',)
    return ('e',) * count


def _template(description, symbols, indices):
    """The description with each index value replaced by `{symbol}` (None if two symbols share a value)."""
    if len(set(indices)) < len(indices):
        return None
    text = description.replace('{', '{{').replace('}', '}}')
    for symbol, value in zip(symbols, indices):
        text = re.sub(rf'(?<![\d.]){value}(?![\d.])', f'{{{symbol}}}', text)
    return text


def _ranges(symbols, group):
    """'i = 0 … 7, e = 0 … 26' over the members [(variable, indices)] of a group, for the positions in `symbols`
    ({position: symbol})."""
    return ', '.join(f'{s} = {min(i[k] for _, i in group)} … {max(i[k] for _, i in group)}' for k, s in symbols.items())


def array_rows(base, members):
    """Rows for the members [(variable, indices)] of one array: one row if one description template
    (`_template`) gives every member's description, else one row per value of the first index that makes
    it so, else one row per member."""
    symbols = index_symbols(base, len(members[0][1]))
    for fixed in (None, *range(len(symbols))):
        groups = {}
        for v, indices in members:
            groups.setdefault(None if fixed is None else indices[fixed], []).append((v, indices))
        rows = []
        for value, group in groups.items():
            variable, indices = max(group, key=lambda m: (len(set(m[1])), m[1]))
            template = _template(variable.description or '', symbols, indices)
            if template is None or any(template.format(**dict(zip(symbols, i))) != (v.description or '')
                                       for v, i in group):
                break
            shown = [str(value) if k == fixed else s for k, s in enumerate(symbols)]
            free = {k: s for k, s in enumerate(symbols) if k != fixed}
            rows.append(variable_row(variable, f"`{base}[{','.join(shown)}]`",
                                     f"{template.format(**dict(zip(symbols, shown)))} ({_ranges(free, group)})",
                                     sorted({v.start for v, _ in group}, key=str)))
        else:
            return rows
    return [variable_row(v, f'`{v.name}`', v.description or '') for v, _ in members]


def variable_row(variable, name, description, starts=None):
    """A table row of `variable`, shown as `name` with `description`; `starts`: the start values of the array
    members it stands for (several: 'a or b', by index)."""
    low, high = variable.min, variable.max
    bounds = '' if low is None and high is None else f"[{'−∞' if low is None else low}, {'∞' if high is None else high}]"
    shown = lambda start: f'`{start}`' if variable.type == 'String' else start
    starts = [variable.start] if starts is None else starts
    start = '' if starts == [None] else ' or '.join(str(shown(s)) for s in starts) + (' (by index)' if len(starts) > 1 else '')
    return (name, variable.causality, variable.variability, variable.type, variable.unit or '', start, bounds,
            description.replace('|', '\\|'))


def variable_table(model_description):
    """Markdown table of every variable, in the modelDescription's order (an array at its first member)."""
    arrays, order = {}, []
    for v in model_description.modelVariables:
        base, indices = split_name(v.name)
        key = base if indices else v.name
        if key not in arrays:
            order.append(key)
        arrays.setdefault(key, []).append((v, indices))
    rows = []
    for key in order:
        members = arrays[key]
        rows += array_rows(key, members) if members[0][1] else [variable_row(members[0][0], f'`{key}`',
                                                                              members[0][0].description or '')]
    lines = ['| ' + ' | '.join(COLUMNS) + ' |', '|' + '---|' * len(COLUMNS)]
    return '\n'.join(lines + ['| ' + ' | '.join(str(c) for c in row) + ' |' for row in rows])


def connection_table(ndir):
    """The coupling connections of driver.ssp.connections, arrays as one row."""
    from driver.ssp import connections
    rows = {}
    for a, ca, b, cb in connections(ndir):
        (base_a, ia), (base_b, _) = split_name(ca), split_name(cb)
        key = (a, base_a + ('[i]' if ia else ''), b, base_b + ('[i]' if ia else ''))
        rows.setdefault(key, None)
    lines = ['| from | output | to | input |', '|---|---|---|---|']
    return '\n'.join(lines + [f'| {a} | `{ca}` | {b} | `{cb}` |' for a, ca, b, cb in rows])


def document(reference, fmu):
    """The Markdown text of `reference` for the built FMU `fmu`."""
    md = read_model_description(fmu)
    ndir = sum(split_name(v.name)[0] == 'stroke_tangent' for v in md.modelVariables)
    units = ', '.join(f'`{u.name}`' for u in md.unitDefinitions)
    return '\n'.join([
        f'# {reference.title}', '',
        f'Generated by `python -m driver.interface_reference` from the modelDescription.xml of the built FMU'
        + ('' if reference.scene is None else f' (built for `models/{reference.scene}.toml`)')
        + '; do not edit: `tests/test_interface_reference.py` fails when this file and a fresh build differ.', '',
        f'Model `{md.modelName}`, FMI {md.fmiVersion} co-simulation, {len(md.modelVariables)} variables, '
        f'{ndir} design directions i = 0 … {ndir - 1} (fixed at build time). {md.description}', '',
        f'Units declared: {units}. A tangent `*_tangent[...]` has the unit `<signal unit>/design_unit`: the '
        f'derivative along design direction i, whose unit the host chooses (docs/fmu_and_master.md, '
        f'"Units of tangents").', '',
        '## Coupling connections for the design gradients', '',
        'What a master (or the exported SSP file, driver/ssp.py) connects between the two FMUs, for every '
        'direction i; each output is passed on at every communication point like its value (how: '
        '[docs/fmu_and_master.md](../fmu_and_master.md#connecting-a-master-for-design-gradients)). '
        'An input left unconnected stays 0 and gives wrong gradients without any error.', '',
        connection_table(ndir), '',
        'Not connected: the valve command (the master\'s input) and the mechanism\'s `actuator_force_rate`, '
        '`actuator_force_rate_tangent[i]`, the drift of the master\'s correction passes (driver/master.py), which '
        'a host that repeats no step leaves at 0. `holding_force` is read by the cylinder at initialisation, '
        'when its `initial_force_balance` is true.', '',
        '## Variables', '',
        variable_table(md), ''])


def generate(references=REFERENCES):
    """{path: text} of every reference, each from a fresh (or cached, same content) build."""
    return {FOLDER / f'{r.stem}.md': document(r, Path(r.build())) for r in references}


def main(argv=None):
    parser = argparse.ArgumentParser(prog='python -m driver.interface_reference', description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true', help='write nothing; exit 1 if a file differs from a build')
    args = parser.parse_args(argv)
    print(f"building the FMUs of {len(REFERENCES)} references (cached builds are reused) ...", flush=True)
    texts = generate()
    stale = [p for p, text in texts.items() if not p.is_file() or p.read_text() != text]
    if args.check:
        for p in stale:
            print(f"stale: {p.relative_to(ROOT)} differs from the built FMU's modelDescription; "
                  f"run python -m driver.interface_reference", file=sys.stderr)
        return 1 if stale else 0
    FOLDER.mkdir(parents=True, exist_ok=True)
    for p, text in texts.items():
        p.write_text(text)
        print(f"wrote {p.relative_to(ROOT)}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
