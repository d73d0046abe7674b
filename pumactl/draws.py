"""Monte-Carlo scenario sets: the study's held-out test set and the tuner's random training set.

Both are drawn from one distribution (:func:`draw_scenarios`), so tuning on ``random:N`` is
tuning on a sample of the test distribution, not on a handful of hand-picked cases:

* payload 0–10 kg at a random flange offset (x, y in ±5 cm, z in 0–20 cm of the link-6 frame);
* nominal-model mass/inertia error ±20 %;
* a constant, step, sine or band-limited noise disturbance of 0–50 % of the move's peak
  torque (the paper's ``tau_d`` is 10 %);
* a fresh run seed (noise disturbance) and sensor-noise seed of the hardware profile.

The test set draws every scenario independently. The training set is **stratified** by
disturbance kind (:func:`random_training_set`): its kinds come in blocks of the four, each
block a random permutation, so every training set of four or more scenarios holds every kind
(the ``random:8`` draw of seed 0 had held no noise scenario, 4 constant, 1 step, 3 sine,
while noise is a quarter of the test set); everything else of a scenario is drawn as for the
test set.

The two sets are independent streams (``SeedSequence([seed, stream, i])``: 7919 for the test
set, 4099 for training) and their seeds are **disjoint by construction**: every test seed lies
in ``[1, 2**62)``, every training seed in ``[2**62, 2**63 − 1)`` (0 is the seed of the
paper-scenario training runs, so neither set uses it). A scenario is a plain dict of
:class:`~pumactl.sweep.RunSpec` fields plus ``noise_seed`` and ``kind``;
:func:`scenario_spec` makes it a run.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from pumactl.config import DEFAULT_DT_S

__all__ = ["DISTURBANCE_KINDS", "TEST_SEEDS", "TRAIN_SEEDS", "draw_scenarios", "held_out_set",
           "random_training_set", "scenario_spec", "stratified_kinds"]

DISTURBANCE_KINDS = ("constant", "step", "sine", "noise")
TEST_SEEDS: tuple[int, int] = (1, 2**62)
"""Half-open range of the test set's run and sensor-noise seeds."""
TRAIN_SEEDS: tuple[int, int] = (2**62, 2**63 - 1)
"""Half-open range of the random training set's run and sensor-noise seeds."""
_TEST_STREAM = 7919
_TRAIN_STREAM = 4099


def _count(name: str, n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {n!r}")
    return int(n)


def stratified_kinds(n: int, seed: int, stream: int) -> list[str]:
    """``n`` disturbance kinds in blocks of :data:`DISTURBANCE_KINDS`, each block a random
    permutation (``SeedSequence([seed, stream, n, 1])``): every block of four holds each
    kind once, so any ``n ≥ 4`` holds every kind and the counts differ by at most one."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), stream, int(n), 1]))
    order: list[int] = []
    while len(order) < n:
        order += [int(j) for j in rng.permutation(len(DISTURBANCE_KINDS))]
    return [DISTURBANCE_KINDS[j] for j in order[:n]]


def draw_scenarios(n: int, seed: int, stream: int, seeds: tuple[int, int], *,
                   stratified: bool = False) -> list[dict[str, Any]]:
    """``n`` scenarios of the distribution above, scenario ``i`` from
    ``SeedSequence([seed, stream, i])``, run and noise seeds unique and in ``seeds``; with
    ``stratified`` the disturbance kinds from :func:`stratified_kinds` (the rest of each
    scenario drawn as without)."""
    out = []
    used: set[int] = set()
    kinds = stratified_kinds(n, seed, stream) if stratified else None
    for i in range(n):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), stream, i]))
        kind = DISTURBANCE_KINDS[int(rng.integers(0, len(DISTURBANCE_KINDS)))]
        if kinds is not None:  # drawn above all the same: the rest of the draw is unchanged
            kind = kinds[i]
        amp = float(rng.uniform(0.0, 0.5))
        drawn: list[int] = []
        while len(drawn) < 2:
            s = int(rng.integers(*seeds))
            if s not in used:
                used.add(s)
                drawn.append(s)
        out.append({
            "kind": kind,
            "payload_kg": float(rng.uniform(0.0, 10.0)),
            "payload_x_m": float(rng.uniform(-0.05, 0.05)),
            "payload_y_m": float(rng.uniform(-0.05, 0.05)),
            "payload_z_m": float(rng.uniform(0.0, 0.2)),
            "mass_error": float(rng.uniform(-0.2, 0.2)),
            "disturbance_scale": 0.0 if kind == "noise" else amp,
            "disturbance_kind": "constant" if kind == "noise" else kind,
            "noise_scale": amp if kind == "noise" else 0.0,
            "seed": drawn[0], "noise_seed": drawn[1],
        })
    return out


def held_out_set(n: int, seed: int = 0) -> list[dict[str, Any]]:
    """The study's ``n`` held-out test scenarios (seeds in :data:`TEST_SEEDS`)."""
    return draw_scenarios(_count("test_size", n), seed, _TEST_STREAM, TEST_SEEDS)


def random_training_set(n: int, seed: int = 0) -> list[dict[str, Any]]:
    """The tuner's ``n`` random training scenarios (seeds in :data:`TRAIN_SEEDS`), stratified
    by disturbance kind (:func:`stratified_kinds`)."""
    return draw_scenarios(_count("random training size", n), seed, _TRAIN_STREAM,
                          TRAIN_SEEDS, stratified=True)


def hardware_with_noise_seed(hardware: Any, noise_seed: int) -> str:
    """The RunSpec ``hardware`` field of ``hardware`` with its sensor-noise seed replaced."""
    from pumactl.hardware import HardwareProfile, get_hardware
    from pumactl.sweep import hardware_field

    profile = get_hardware(json.loads(hardware) if isinstance(hardware, str)
                           and hardware.startswith("{") else hardware)
    data = profile.to_dict()
    data.pop("resolution_rad", None)
    return hardware_field(HardwareProfile.from_dict({**data, "noise_seed": int(noise_seed)}))


def scenario_spec(controller: str, scenario: Mapping[str, Any], params: Mapping[str, Any],
                  *, hardware: Any = "puma", duration_s: float, hold_s: float,
                  dt_s: float = DEFAULT_DT_S) -> Any:
    """The :class:`~pumactl.sweep.RunSpec` of a drawn scenario on ``hardware`` with the
    scenario's sensor-noise seed (``dt_s``: its physics step, :attr:`RunSpec.dt_s`)."""
    from pumactl.sweep import RunSpec

    fields = {k: v for k, v in scenario.items() if k not in ("kind", "noise_seed", "name")}
    return RunSpec(controller, **fields, duration_s=duration_s, hold_s=hold_s,
                   hardware=hardware_with_noise_seed(hardware, int(scenario["noise_seed"])),
                   params=dict(params), dt_s=dt_s)
