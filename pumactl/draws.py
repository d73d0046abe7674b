"""Monte-Carlo scenario sets: the study's held-out test set and the tuner's random training set.

Both are drawn from one distribution (:func:`draw_scenarios`), so tuning on ``random:N`` is
tuning on a sample of the test distribution, not on a handful of hand-picked cases. Each
scenario, independently:

* payload 0–10 kg at a random flange offset (x, y in ±5 cm, z in 0–20 cm of the link-6 frame);
* nominal-model mass/inertia error per link: six independent errors ``e_i`` uniform in
  ±20 % (link ``i``'s mass and inertia in the controller's model are ``1 + e_i`` times the
  plant's);
* a constant, step, sine or band-limited noise disturbance (each kind with probability 1/4)
  of size ``s`` uniform in 0–0.5 (the paper's ``tau_d`` is 0.1: 10 % of its move's peak
  torque) in a drawn **direction**: ``u`` uniform on the unit sphere of R⁶ (six standard
  normals, normalised), the torque ``(s / 0.1)·‖tau_d ⊘ τ_lim‖·(u ⊙ τ_lim)`` [N·m] with
  ``τ_lim`` the joints' torque limits (:func:`pumactl.sweep.disturbance_amplitude`: as
  large, in limit-normalised norm, as the paper's disturbance of the same ``s``);
* a drawn **move** (:mod:`pumactl.moves`): family ``line`` (a straight tool-space line)
  with probability :data:`LINE_SHARE` (1/4), else ``joint`` (``jtraj``); start and goal in
  the joint ranges less 10 % at each end; duration uniform in ``[0.4·D, 1.6·D]`` rounded
  to 1 ms, ``D`` the study's move length (default 5 s: 2–8 s); peak joint speeds at most
  80 % of the limits; its move-speed class recorded;
* a fresh run seed (noise disturbance) and sensor-noise seed of the hardware profile.

The test set draws every scenario independently. The training set is **stratified**
(:func:`random_training_set`): its disturbance kinds come in blocks of the four, each block a
random permutation, and its move families in blocks of four holding one ``line`` and three
``joint`` (the test set's shares), each block a random permutation, so every training set of
:data:`MIN_TRAINING_SIZE` (4) or more scenarios holds every kind and both families (the
``random:8`` draw of seed 0 had once held no noise scenario, 4 constant, 1 step, 3 sine, while
noise is a quarter of the test set); a smaller one is refused. Everything else of a scenario
is drawn as for the test set.

The two sets are independent streams (``SeedSequence([seed, stream, i])`` for scenario ``i``,
its move from ``SeedSequence([seed, stream, i, 2])``: 7919 for the test set, 4099 for
training) and their seeds are **disjoint by construction**: every test seed lies in
``[1, 2**62)``, every training seed in ``[2**62, 2**63 − 1)`` (0 is the seed of the
paper-scenario training runs, so neither set uses it). A scenario is a plain dict of
:class:`~pumactl.sweep.RunSpec` fields plus ``noise_seed``, ``kind``, ``move_family``,
``peak_speed_ratio`` and ``speed_class``; :func:`scenario_spec` makes it a run.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from pumactl import moves
from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S

__all__ = ["DISTURBANCE_KINDS", "LINE_SHARE", "MIN_TRAINING_SIZE", "SCENARIO_META",
           "TEST_SEEDS", "TRAIN_SEEDS", "distribution", "draw_scenarios", "held_out_set",
           "random_training_set", "scenario_spec", "stratified_families", "stratified_kinds"]

DISTURBANCE_KINDS = ("constant", "step", "sine", "noise")
TEST_SEEDS: tuple[int, int] = (1, 2**62)
"""Half-open range of the test set's run and sensor-noise seeds."""
TRAIN_SEEDS: tuple[int, int] = (2**62, 2**63 - 1)
"""Half-open range of the random training set's run and sensor-noise seeds."""
_TEST_STREAM = 7919
_TRAIN_STREAM = 4099
LINE_SHARE: float = 0.25
"""Share of the tool-space lines among drawn moves (the rest are ``jtraj`` moves)."""
_FAMILY_BLOCK: tuple[str, ...] = ("joint", "joint", "joint", "line")
"""One block of a stratified training set's move families (its shares: :data:`LINE_SHARE`)."""
MIN_TRAINING_SIZE: int = max(len(DISTURBANCE_KINDS), len(_FAMILY_BLOCK))
"""Fewest random training scenarios: enough to hold every disturbance kind and move family."""
DURATION_FACTORS: tuple[float, float] = (0.4, 1.6)
"""A drawn move lasts ``U(0.4, 1.6)·D`` (``D`` the study's move length, default 5 s)."""
SCENARIO_META: tuple[str, ...] = ("kind", "noise_seed", "name", "move_family",
                                  "peak_speed_ratio", "speed_class")
"""Keys of a drawn scenario that are not :class:`~pumactl.sweep.RunSpec` fields."""


def _count(name: str, n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {n!r}")
    return int(n)


def stratified_kinds(n: int, seed: int, stream: int) -> list[str]:
    """``n`` disturbance kinds in blocks of :data:`DISTURBANCE_KINDS`, each block a random
    permutation (``SeedSequence([seed, stream, n, 1])``): every block of four holds each
    kind once, so any ``n ≥ 4`` holds every kind and the counts differ by at most one."""
    return _blocks(n, DISTURBANCE_KINDS, [int(seed), stream, int(n), 1])


def stratified_families(n: int, seed: int, stream: int) -> list[str]:
    """``n`` move families in blocks of three ``joint`` and one ``line``, each block a
    random permutation (``SeedSequence([seed, stream, n, 3])``): any ``n ≥ 4`` holds both."""
    return _blocks(n, _FAMILY_BLOCK, [int(seed), stream, int(n), 3])


def _blocks(n: int, block: tuple[str, ...], entropy: list[int]) -> list[str]:
    rng = np.random.default_rng(np.random.SeedSequence(entropy))
    order: list[str] = []
    while len(order) < n:
        order += [block[int(j)] for j in rng.permutation(len(block))]
    return order[:n]


def _duration_range(duration_s: float) -> tuple[float, float]:
    d = float(duration_s)
    if not (np.isfinite(d) and d > 0.0):
        raise ValueError(f"duration_s must be a finite time > 0 [s], got {duration_s!r}")
    return DURATION_FACTORS[0] * d, DURATION_FACTORS[1] * d


def distribution(duration_s: float = DEFAULT_DURATION_S) -> dict[str, Any]:
    """The scenario distribution as plain data (what study.json records beside the draws)."""
    lo, hi = _duration_range(duration_s)
    return {
        "version": 2,
        "payload_kg": [0.0, 10.0], "payload_x_m": [-0.05, 0.05], "payload_y_m": [-0.05, 0.05],
        "payload_z_m": [0.0, 0.2],
        "link_mass_errors": "six independent U(-0.2, 0.2), one per link",
        "disturbance_kinds": list(DISTURBANCE_KINDS), "disturbance_size": [0.0, 0.5],
        "disturbance_direction": "u uniform on the unit sphere of R^6; torque "
                                 "(s/0.1)*|tau_d/tau_lim|*(u*tau_lim)",
        "move_families": {"joint": 1.0 - LINE_SHARE, "line": LINE_SHARE},
        "move_duration_s": [lo, hi], "joint_range_trim": moves.TRIM,
        "peak_speed_fraction": moves.SPEED_FRACTION,
        "speed_classes": {"edges": list(moves.SPEED_CLASS_EDGES),
                          "names": list(moves.SPEED_CLASSES)},
        "training": f"stratified: disturbance kinds in blocks of {len(DISTURBANCE_KINDS)}, "
                    f"move families in blocks of {len(_FAMILY_BLOCK)} (one line); at least "
                    f"{MIN_TRAINING_SIZE} scenarios",
    }


def _draw_move(seed: int, stream: int, i: int, family: str | None, duration_s: float
               ) -> dict[str, Any]:
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), stream, i, 2]))
    u = float(rng.random())  # drawn all the same: a stratified family leaves the rest as is
    fam = family if family is not None else ("line" if u < LINE_SHARE else "joint")
    return moves.draw_move(rng, fam, _duration_range(duration_s))


def draw_scenarios(n: int, seed: int, stream: int, seeds: tuple[int, int], *,
                   stratified: bool = False, duration_s: float = DEFAULT_DURATION_S
                   ) -> list[dict[str, Any]]:
    """``n`` scenarios of the distribution above, scenario ``i`` from
    ``SeedSequence([seed, stream, i])`` (its move from ``[seed, stream, i, 2]``), run and
    noise seeds unique and in ``seeds``, moves of ``U(0.4, 1.6)·duration_s``; with
    ``stratified`` the disturbance kinds from :func:`stratified_kinds` and the move families
    from :func:`stratified_families` (the rest of each scenario drawn as without)."""
    out = []
    used: set[int] = set()
    kinds = stratified_kinds(n, seed, stream) if stratified else None
    families = stratified_families(n, seed, stream) if stratified else None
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
        payload = {"payload_kg": float(rng.uniform(0.0, 10.0)),
                   "payload_x_m": float(rng.uniform(-0.05, 0.05)),
                   "payload_y_m": float(rng.uniform(-0.05, 0.05)),
                   "payload_z_m": float(rng.uniform(0.0, 0.2))}
        link_errors = [float(e) for e in rng.uniform(-0.2, 0.2, 6)]
        g = rng.standard_normal(6)
        direction = [float(x) for x in g / np.linalg.norm(g)]
        move = _draw_move(seed, stream, i, None if families is None else families[i],
                          duration_s)
        out.append({
            "kind": kind, **payload,
            "link_mass_errors": link_errors,
            "disturbance_scale": 0.0 if kind == "noise" else amp,
            "disturbance_kind": "constant" if kind == "noise" else kind,
            "noise_scale": amp if kind == "noise" else 0.0,
            "disturbance_direction": direction,
            **move,
            "seed": drawn[0], "noise_seed": drawn[1],
        })
    return out


def held_out_set(n: int, seed: int = 0, duration_s: float = DEFAULT_DURATION_S
                 ) -> list[dict[str, Any]]:
    """The study's ``n`` held-out test scenarios (seeds in :data:`TEST_SEEDS`; moves of
    ``U(0.4, 1.6)·duration_s``)."""
    return draw_scenarios(_count("test_size", n), seed, _TEST_STREAM, TEST_SEEDS,
                          duration_s=duration_s)


def random_training_set(n: int, seed: int = 0, duration_s: float = DEFAULT_DURATION_S
                        ) -> list[dict[str, Any]]:
    """The tuner's ``n`` random training scenarios (seeds in :data:`TRAIN_SEEDS`), stratified
    by disturbance kind (:func:`stratified_kinds`) and move family
    (:func:`stratified_families`).

    Raises:
        ValueError: ``n`` < :data:`MIN_TRAINING_SIZE` (too few to hold every kind and
            family).
    """
    n = _count("random training size", n)
    check_training_size(n)
    return draw_scenarios(n, seed, _TRAIN_STREAM, TRAIN_SEEDS, stratified=True,
                          duration_s=duration_s)


def check_training_size(n: int) -> None:
    """Refuse a random training set too small to hold every disturbance kind and move
    family."""
    if n < MIN_TRAINING_SIZE:
        raise ValueError(
            f"a random training set needs at least {MIN_TRAINING_SIZE} scenarios to hold "
            f"every disturbance kind ({', '.join(DISTURBANCE_KINDS)}) and move family "
            f"({', '.join(moves.MOVE_FAMILIES)}), got {n}")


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
    scenario's sensor-noise seed (``dt_s``: its physics step, :attr:`RunSpec.dt_s`); its own
    move and duration when it has one (a drawn move), else ``duration_s``."""
    from pumactl.sweep import RunSpec

    fields = {k: v for k, v in scenario.items() if k not in SCENARIO_META}
    fields.setdefault("duration_s", duration_s)
    return RunSpec(controller, **fields, hold_s=hold_s,
                   hardware=hardware_with_noise_seed(hardware, int(scenario["noise_seed"])),
                   params=dict(params), dt_s=dt_s)
