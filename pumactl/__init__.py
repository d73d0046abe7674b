"""pumactl: the PUMA 560 in MuJoCo, computed-torque and fuzzy-logic control."""

from __future__ import annotations

__version__ = "0.1.0"
