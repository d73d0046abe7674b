"""A user torque law with a batched form: PD with gravity compensation and a leaky integral
of the error. ``torque`` is the per-run law; ``batched`` gives the lockstep loop (sweeps,
tunes, studies) one object that does the same for all runs of a batch in one call per
control step. Run it with ``pumactl sweep --controller examples.my_batched_law:MyPIDG``
from the repository root; without ``batched`` it would give the same numbers, per run."""
import numpy as np

from pumactl.controllers.torque import TorqueLaw


class MyPIDG(TorqueLaw):
    """tau = Kp·e + Ki·z + Kd·ė + g(q) [N·m], ż = e − z/T_leak, e = q_d − q [rad]."""

    label = "my PID+g"
    tunable = [("kp", 10.0, 3000.0), ("ki", 0.0, 3000.0), ("kd", 1.0, 300.0)]

    def __init__(self, kp=300.0, ki=100.0, kd=40.0, leak_s=1.0):
        self.kp, self.ki, self.kd, self.leak_s = float(kp), float(ki), float(kd), float(leak_s)
        self.z = np.zeros(6)                                   # the integral [rad·s]

    def reset(self, model):
        self.z[:] = 0.0

    def torque(self, t, q, qd, ref, model, out):
        e = ref.q - q
        out[:] = self.kp * e + self.ki * self.z + self.kd * (ref.qd - qd) + model.gravity(q)
        self.z += model.control_period_s * (e - self.z / self.leak_s)   # after the torque

    def params(self):
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "leak_s": self.leak_s}

    @classmethod
    def batched(cls, laws, nominal):
        return _Batched(laws, nominal)


class _Batched:
    """The same law for n runs: gains stacked (n, 1), the integral in an (n, 6) array."""

    def __init__(self, laws, nominal):
        col = lambda name: np.array([[getattr(law, name)] for law in laws])  # noqa: E731
        self.kp, self.ki, self.kd, self.leak_s = (col(x) for x in ("kp", "ki", "kd", "leak_s"))
        self.z = np.zeros((nominal.n, 6))                      # as reset leaves it
        self.dt = nominal.control_period_s

    def torque(self, t, q, qd, ref, nominal, out):             # q, qd, out: (n, 6)
        e = ref.q - q
        out[:] = self.kp * e + self.ki * self.z + self.kd * (ref.qd - qd) + nominal.gravity()
        self.z += self.dt * (e - self.z / self.leak_s)
