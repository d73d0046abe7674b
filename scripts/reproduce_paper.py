#!/usr/bin/env python3
"""Reproduce the paper's figures, tables and video: a thin wrapper over `pumactl reproduce`.

    python scripts/reproduce_paper.py --out out/paper [--no-video] [--overwrite]

Every option of `pumactl reproduce --help` is accepted.
"""

from __future__ import annotations

import sys

from pumactl.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
