"""Shared fixtures: the reference data in tests/data (provenance in tests/data/README.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"


def load_json(name: str) -> dict:
    with open(DATA / name, encoding="utf-8") as fh:
        return json.load(fh)


@pytest.fixture(scope="session")
def rne_states() -> list[dict]:
    """States of rne_reference.json (``public`` list) with numpy arrays."""
    states = []
    for s in load_json("rne_reference.json")["public"]:
        st = dict(s)
        for key in ("q", "qd", "qdd", "inertia_rigid", "fkine_ee"):
            st[key] = np.asarray(s[key], dtype=float)
        st["tau"] = {k: np.asarray(v, dtype=float) for k, v in s["tau"].items()}
        states.append(st)
    return states


@pytest.fixture(scope="session")
def kin_ref() -> dict:
    return load_json("kinematics_reference.json")


@pytest.fixture(scope="session")
def akb_ref() -> dict:
    return load_json("akb_params.json")
