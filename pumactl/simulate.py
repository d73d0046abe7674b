"""The public API of one closed-loop run: ``from pumactl.simulate import simulate``.

The code lives in :mod:`pumactl.sim` (set-up, the serial loop, guards, the result); this
module names what a user calls. See :func:`simulate` for the timing conventions.
"""

from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S, DEFAULT_HOLD_S, RunConfig
from pumactl.sim.guards import SimulationDiverged
from pumactl.sim.result import SimResult
from pumactl.sim.serial import simulate
from pumactl.sim.setup import plant_model, reference

__all__ = [
    "DEFAULT_DT_S", "DEFAULT_DURATION_S", "DEFAULT_HOLD_S", "RunConfig", "SimResult",
    "SimulationDiverged", "plant_model", "reference", "simulate",
]
