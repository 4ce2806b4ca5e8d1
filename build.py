#!/usr/bin/env python3
"""Build every FMU of the project: `python build.py [--force] [--ndir N] [--dest DIR] [--scene FILE]`.

A thin script for a checkout; the build is `driver.build_fmus` (`python -m driver build`, same options).
"""
import sys
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parent / 'fmu_src')]

from driver.cli import main  # noqa: E402  (needs the path above)

if __name__ == '__main__':
    sys.exit(main(['build', *sys.argv[1:]]))
