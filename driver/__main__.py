"""`python -m driver <command>`: see driver/cli.py."""
import os
import sys

from driver.cli import main

code = main()
sys.stdout.flush()
sys.stderr.flush()
# pythonfmu FMUs loaded into this process (fmpy) corrupt the heap when the interpreter
# tears their objects down ("corrupted double-linked list"); everything is written by
# now, so leave without that teardown.
os._exit(code or 0)
