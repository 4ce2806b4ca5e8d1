"""Command line: `python -m driver <command> ...`.

A command is a module with `add_arguments(parser)` and `run(args) -> exit code`,
registered by one line in `COMMANDS` (imported only when chosen).  What the commands
share is in driver/scenes.py (`resolve_scene`) and driver/progress.py (`print_progress`).
"""
import argparse
import importlib
import sys

COMMANDS = {
    'simulate': ('driver.simulate', 'run a scene and write its outputs (CSV, NPZ) and a plot'),
    'cosim': ('driver.cosim', 'co-simulate the mechanism and hydraulic FMUs with sensitivities; CSV, plot, SSP'),
    'optimize': ('driver.optimize', 'minimise the structural mass under KS stress constraints (SLSQP or MMA)'),
    'study': ('driver.study', 'design of experiments over design variables and loads: CSV table and plots'),
    'build': ('driver.build_fmus', 'build the FMUs (into $FLEXDESIGN_BUILD_DIR or ~/.cache/flexdesign/fmus)'),
}


def main(argv=None):
    """Parse the arguments and run the command; only the chosen command's module is imported (so that
    `--help` and argument errors answer at once, before any kernel is compiled)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog='python -m driver', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True, metavar='command')
    chosen = argv[0] if argv and argv[0] in COMMANDS else None
    module = importlib.import_module(COMMANDS[chosen][0]) if chosen else None
    for name, (_, help_text) in COMMANDS.items():
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            module.add_arguments(command_parser)
    args = parser.parse_args(argv)
    from driver.build_fmus import BuildError
    try:
        return module.run(args)
    except BuildError as exc:              # a missing prerequisite or a failed FMU build: the message says which
        print(f'error: {exc}', file=sys.stderr)
        return 2
