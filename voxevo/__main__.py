"""Allows `python -m voxevo`."""

import sys

from voxevo.cli import main

sys.exit(main())
