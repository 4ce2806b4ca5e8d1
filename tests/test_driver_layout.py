"""The layout of driver/ (docs/layout.md): the module map lists every module with the driver modules it
imports, and those imports have no cycle but the one the map names (build_fmus ⇄ cli)."""
import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: import cycles among the driver's modules that docs/layout.md names as left (none)
KNOWN_CYCLES = set()


def driver_imports(path):
    """The driver modules `path` imports, at its top or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module == 'driver':
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.module or '').startswith('driver.'):
            names.add(node.module.split('.')[1])
        elif isinstance(node, ast.Import):
            names |= {a.name.split('.')[1] for a in node.names if a.name.startswith('driver.')}
    return names - {path.stem}


def imports_of_every_module():
    return {p.stem: driver_imports(p) for p in sorted((ROOT / 'driver').glob('*.py')) if p.stem != '__init__'}


def documented_map():
    """{module: imports} of the module map in docs/layout.md."""
    text = (ROOT / 'docs' / 'layout.md').read_text()
    table = text[text.index('## Module map'):text.index('## Before')]
    rows = re.findall(r'^\| `driver/(\w+)\.py` \|[^|]*\| ([^|]*) \|$', table, flags=re.M)
    return {module: {n.strip() for n in imports.split(',')} - {'–'} for module, imports in rows}


def cycles(graph):
    """Every import cycle as the sorted tuple of its modules."""
    found = set()

    def walk(start, node, path):
        for nxt in graph.get(node, ()):
            if nxt == start:
                found.add(tuple(sorted(path)))
            elif nxt not in path:
                walk(start, nxt, path + [nxt])

    for module in graph:
        walk(module, module, [module])
    return found


def test_the_module_map_lists_every_module_and_its_imports():
    assert documented_map() == imports_of_every_module()


def test_the_driver_modules_import_no_cycle():
    assert cycles(imports_of_every_module()) == KNOWN_CYCLES
