#!/usr/bin/env python3
"""Render an MP4 of a run: a thin wrapper over `pumactl video`.

    python scripts/make_video.py --compare --scenario disturbance+payload --out out/compare.mp4
    python scripts/make_video.py --controller flc --scenario payload --camera wrist

Every option of `pumactl video --help` is accepted.
"""

from __future__ import annotations

import sys

from pumactl.cli import main

if __name__ == "__main__":
    sys.exit(main(["video", *sys.argv[1:]]))
