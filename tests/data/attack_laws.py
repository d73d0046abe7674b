"""User laws that misbehave, for tests/test_hardening_round3.py and scripts/attack.py
(copied into a run's folder as ``laws.py``): one raises, one writes a wrong-shaped ``u``, one
prints to stdout, reports a NaN parameter and has a label with a newline and a pipe."""
import numpy as np

from pumactl.controllers.base import OuterLoopLaw


class Raises(OuterLoopLaw):
    def compute(self, e, de, dt, out):
        raise ValueError("the law's own ValueError")

    def params(self):
        return {}


class WrongShape(OuterLoopLaw):
    def compute(self, e, de, dt, out):
        out[:] = np.zeros(3)
        return out

    def params(self):
        return {}


class Chatty(OuterLoopLaw):
    label = "two\nlines | pipe"

    def __init__(self, kp=100.0, kv=20.0, odd=float("nan")):
        self.kp, self.kv, self.odd = kp, kv, odd
        print("a plugin printing to stdout")

    def compute(self, e, de, dt, out):
        np.multiply(self.kp, e, out=out)
        out += self.kv * de
        return out

    def params(self):
        return {"kp": self.kp, "kv": self.kv, "odd": self.odd}
