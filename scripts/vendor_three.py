"""Rebuild the vendored three.js bundle of the replay page (``pumactl/web/three.min.js``).

The replay page (:mod:`pumactl.replay`) must work offline, opened from disk: no CDN, and no
ES modules either (Chromium refuses ``<script type="module">`` from ``file://`` URLs). So the
pinned ``three`` package from the npm registry and its ``OrbitControls`` are bundled by
esbuild into one minified classic script that defines the global ``THREE``
(``THREE.OrbitControls`` included). three.js ships no minified build since r1xx; esbuild
minifies and keeps the licence header (``--legal-comments=eof``); the MIT licence file is
copied beside the bundle.

Needs ``npm`` (Node.js); the page and its tests do not. Run from the repository root::

    python scripts/vendor_three.py          # three and esbuild at the pinned versions

and commit ``pumactl/web/three.min.js`` and ``pumactl/web/three-LICENSE.txt``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

THREE_VERSION = "0.187.0"
ESBUILD_VERSION = "0.28.2"
WEB = Path(__file__).resolve().parents[1] / "pumactl" / "web"
ENTRY = ("export * from 'three';\n"
         "export { OrbitControls } from 'three/addons/controls/OrbitControls.js';\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--three", default=THREE_VERSION, help=f"three version ({THREE_VERSION})")
    ap.add_argument("--esbuild", default=ESBUILD_VERSION,
                    help=f"esbuild version ({ESBUILD_VERSION})")
    args = ap.parse_args(argv)
    npm = shutil.which("npm")
    if npm is None:
        print("vendor_three: npm not found (install Node.js)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "entry.js").write_text(ENTRY)
        subprocess.run([npm, "install", "--no-save", "--no-audit", "--no-fund",
                        f"three@{args.three}", f"esbuild@{args.esbuild}"], cwd=work,
                       check=True)
        banner = (f"/* three.js {args.three} (MIT, see three-LICENSE.txt) with OrbitControls, "
                  f"bundled by esbuild {args.esbuild} by scripts/vendor_three.py */")
        subprocess.run([str(work / "node_modules" / ".bin" / "esbuild"), "entry.js",
                        "--bundle", "--minify", "--format=iife", "--global-name=THREE",
                        "--legal-comments=eof", "--target=es2020", f"--banner:js={banner}",
                        "--outfile=three.min.js"], cwd=work, check=True)
        WEB.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(work / "three.min.js", WEB / "three.min.js")
        shutil.copyfile(work / "node_modules" / "three" / "LICENSE", WEB / "three-LICENSE.txt")
    print(f"wrote {WEB / 'three.min.js'} ({(WEB / 'three.min.js').stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
