"""pumactl: the PUMA 560 in MuJoCo, computed-torque and fuzzy-logic control."""

from __future__ import annotations

from pumactl import _gl  # noqa: F401  (sets MUJOCO_GL before any `import mujoco`)

__version__ = "0.1.0"
