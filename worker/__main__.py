"""Allows `python -m worker --server URL`."""

import sys

from voxevo.cli import main

sys.exit(main(["worker", *sys.argv[1:]]))
