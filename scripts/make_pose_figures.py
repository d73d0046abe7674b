"""Draw docs/figures/named_poses.png: the named poses qz, qr, qs, qn (and the paper's qf)
side by side, rendered off-screen with the package's own renderer.

Usage: ``python scripts/make_pose_figures.py [OUT.png]``.
"""

import sys

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from pumactl import render
from pumactl.model import POSES

NAMES = ("qz", "qr", "qs", "qn", "qf")
FONT = ImageFont.truetype(render._font_file("DejaVuSans.ttf"), 13)
BOLD = ImageFont.truetype(render._font_file("DejaVuSans-Bold.ttf"), 16)


def main(out: str = "docs/figures/named_poses.png") -> None:
    tiles = []
    for name in NAMES:
        q = np.tile(POSES[name], (2, 1))
        frame = render.render_frames(None, np.array([0.0, 1.0]), q, fps=1, width=280,
                                     height=300, camera="wide", framing=False)[0]
        img = Image.fromarray(frame)
        pen = ImageDraw.Draw(img)
        deg = ", ".join(f"{v:g}" for v in np.round(np.degrees(POSES[name]), 1))
        pen.rectangle((0, 0, 280, 44), fill=(30, 32, 38))
        pen.text((8, 3), name, fill=(255, 255, 255), font=BOLD)
        pen.text((8, 24), f"[{deg}]°", fill=(220, 220, 220), font=FONT)
        tiles.append(img)
    sheet = Image.new("RGB", (280 * len(tiles), 300), (255, 255, 255))
    for i, tile in enumerate(tiles):
        sheet.paste(tile, (280 * i, 0))
    sheet.save(out, optimize=True)


if __name__ == "__main__":
    main(*sys.argv[1:])
