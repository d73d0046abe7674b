"""A user torque law: PD computed torque through the nominal model's M and bias. Run it with
``pumactl simulate --controller examples.my_ctc:MyCTC`` from the repository root."""
from pumactl.controllers.torque import TorqueLaw


class MyCTC(TorqueLaw):
    """tau = M(q)·(qdd_d + Kp·e + Kv·ė) + bias(q, qd) [N·m], e = q_d − q [rad]."""

    label = "my CTC"                                   # legends and tables
    tunable = [("kp", 1.0, 1e4), ("kv", 0.1, 500.0)]   # what `pumactl tune` may change

    def __init__(self, kp=100.0, kv=20.0):
        self.kp, self.kv = float(kp), float(kv)

    def torque(self, t, q, qd, ref, model, out):
        u = self.kp * (ref.q - q) + self.kv * (ref.qd - qd)   # [rad/s²]
        out[:] = model.M(q) @ (ref.qdd + u) + model.bias(q, qd)

    def params(self):
        return {"kp": self.kp, "kv": self.kv}
