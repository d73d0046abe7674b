"""Write tests/data/ik_branches_reference.json: the eight ``ikine_a`` branches of the
Robotics Toolbox for random poses of the AKB PUMA, in this model's joint angles.

Needs roboticstoolbox-python (not a pumactl dependency; run it in a separate environment:
``pip install roboticstoolbox-python``). The Toolbox's closed form is for its standard-D-H
``Puma560``; its dimensions are set to the AKB ones (``d1 = 0``, ``d3 = d2 + d3 = 0.1501``,
``d4 = 0.4331``) and each solution is mapped to this model's angles by the map that makes
the two arms coincide link by link (the wrist centre and the joint-3 axis agree for random
angles): ``q_akb = (q1 − π, q2 − π, q3 − π, q4 − π, π − q5, −q6)``, with the
flange frames related by the constant ``E = diag(−1, 1, −1)``. Every mapped solution is
checked against this model's forward kinematics (an ``RevoluteMDH`` robot) to 1e-9.
"""

import json
import sys

import numpy as np
import roboticstoolbox as rtb
from roboticstoolbox import DHRobot, RevoluteMDH
from spatialmath import SE3

A = [0, 0, 0.4318, -0.0203, 0, 0]
ALPHA = [0, -np.pi / 2, 0, np.pi / 2, -np.pi / 2, np.pi / 2]
D = [0, 0.2435, -0.0934, 0.4331, 0, 0]
E = np.diag([-1.0, 1.0, -1.0, 1.0])


def to_akb(qs):
    q = np.r_[qs[:3] - np.pi, qs[3] - np.pi, np.pi - qs[4], -qs[5]]
    return (q + np.pi) % (2 * np.pi) - np.pi


def main(path: str) -> None:
    std = rtb.models.DH.Puma560()
    std.links[0].d = 0.0
    std.links[2].d = D[1] + D[2]
    std.links[3].d = D[3]
    akb = DHRobot([RevoluteMDH(a=A[i], alpha=ALPHA[i], d=D[i]) for i in range(6)])
    rng = np.random.default_rng(22)
    cases = []
    while len(cases) < 12:
        q = rng.uniform(-np.pi, np.pi, 6)
        q[4] = rng.uniform(0.2, 2.9) * rng.choice([-1.0, 1.0])  # away from the wrist singularity
        t = akb.fkine(q).A
        if np.hypot(*t[:2, 3]) < 0.2:  # keep off the shoulder singularity
            continue
        ts = SE3(t @ np.linalg.inv(E), check=False)
        branches = {}
        for cfg in (a + e + w for a in "lr" for e in "ud" for w in "nf"):
            qa = to_akb(std.ikine_a(ts, cfg).q)
            err = np.abs(akb.fkine(qa).A - t).max()
            assert err < 1e-9, (cfg, err)
            branches[cfg] = qa.tolist()
        cases.append({"q": q.tolist(), "pose": t.tolist(), "branches": branches})
    out = {
        "description": __doc__.strip().splitlines()[0] + " Angles [rad], poses [m].",
        "produced_by": f"scripts/make_ik_reference.py, roboticstoolbox-python {rtb.__version__}",
        "cases": cases,
    }
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1)
        fh.write("\n")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tests/data/ik_branches_reference.json")
