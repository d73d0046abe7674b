"""A grid of frames of a comparison video: one row per time, one column per panel.

    .venv/bin/python scripts/video_frames.py out/paper/compare_disturbance+payload.mp4 \
        docs/figures/compare_video_frames.png

makes the README's first picture (t = 0, 3 and 6 s of the reproduce video, its three panels
scaled to 320 × 240 px each). ffmpeg is the one pumactl uses (``render.ffmpeg_exe``).
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video", type=Path, help="the comparison MP4")
    ap.add_argument("out", type=Path, help="the PNG to write")
    ap.add_argument("--times", default="0,3,6", help="frame times [s] (default 0,3,6)")
    ap.add_argument("--panels", type=int, default=3, help="panels side by side (default 3)")
    ap.add_argument("--fps", type=float, default=30.0, help="the video's frame rate (30)")
    ap.add_argument("--width", type=int, default=320, help="panel width in the grid [px]")
    args = ap.parse_args(argv)
    from PIL import Image

    from pumactl.render import ffmpeg_exe

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for t in (float(x) for x in args.times.split(",")):
            png = Path(tmp) / f"{t:g}.png"
            n = round(t * args.fps)
            subprocess.run([ffmpeg_exe(), "-nostdin", "-loglevel", "error", "-y", "-i",
                            str(args.video), "-vf", f"select=eq(n\\,{n})", "-vframes", "1",
                            str(png)], check=True)
            rows.append(Image.open(png).convert("RGB"))
    w, h = rows[0].size
    pw = w // args.panels
    ph = round(h * args.width / pw)
    grid = Image.new("RGB", (args.width * args.panels, ph * len(rows)))
    for r, frame in enumerate(rows):
        for c in range(args.panels):
            panel = frame.crop((c * pw, 0, (c + 1) * pw, h)).resize((args.width, ph),
                                                                    Image.LANCZOS)
            grid.paste(panel, (c * args.width, r * ph))
    grid.save(args.out, optimize=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
