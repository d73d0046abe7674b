"""The fuzzy controller's public names in one place: ``pumactl.fuzzy.load_fis(path)`` reads a
MATLAB Fuzzy Logic Toolbox ``.fis`` file (:mod:`pumactl.controllers.fuzzy.fis`); everything
else of :mod:`pumactl.controllers.fuzzy` (rule tables, engines, :class:`FuzzyLaw`) is here too.
"""

from __future__ import annotations

from pumactl.controllers.fuzzy import *  # noqa: F403  (the package's own __all__)
from pumactl.controllers.fuzzy import __all__ as _package_all
from pumactl.controllers.fuzzy.fis import FisError, FisSystem, load_fis

__all__ = [*_package_all, "FisError", "FisSystem", "load_fis"]
