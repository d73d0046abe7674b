"""MATLAB Fuzzy Logic Toolbox ``.fis`` files: parse, validate, build the fuzzy system.

:func:`load_fis` reads the toolbox's text format (``[System]``, ``[Input1]``, ``[Input2]``,
``[Output1]``, ``[Rules]``; what ``writeFIS`` writes) into a :class:`FisSystem`, which builds

* the scikit-fuzzy ``ControlSystem`` (:meth:`FisSystem.control_system`) and the reference
  engine on it (:meth:`FisSystem.engine` ``("skfuzzy")``), for every system this module
  accepts;
* a fast engine (:meth:`FisSystem.engine` ``("fast")``): the closed-form
  :class:`~pumactl.controllers.fuzzy.engine.FuzzyEngine` when the system has the structure
  that engine evaluates — on every variable 7 triangular sets at ``-1, -2/3, ..., 1`` of the
  normalised range with shoulders at the ends, AND = min, implication = min, aggregation =
  max, centroid, and one rule with weight 1 per (e, Δe) pair: the paper's form, with any rule
  table (:meth:`FisSystem.fast_engine_error` says why not otherwise) — and for every other
  accepted file :class:`~pumactl.controllers.fuzzy.fis_engine.FisEngine`, scikit-fuzzy's
  steps vectorised over the joints.

What is accepted (anything else is refused with an error naming the file, the line and what
was expected): ``Type='mamdani'``; 2 inputs (the error ``e`` [rad], its rate ``Δe``
[rad/s], in that order) and 1 output (``u`` [rad/s²]), as the FLC takes them; symmetric
ranges ``[-a a]`` (the FLC maps zero error to the centre of the universe; ``a`` becomes the
scaling ``S_e``, ``S_de``, ``S_u``); membership functions ``trimf [a b c]``,
``trapmf [a b c d]``, ``gaussmf [sigma c]``, ``gbellmf [a b c]`` (MATLAB's definitions and
parameter order); ``AndMethod`` ``min``/``prod``; ``OrMethod`` ``max``/``probor``;
``ImpMethod`` ``min`` and ``AggMethod`` ``max`` (scikit-fuzzy's Mamdani inference clips and
takes the maximum; it has no product implication or sum aggregation); ``DefuzzMethod``
``centroid``, ``bisector``, ``mom``, ``som``, ``lom``. Rules: ``i j, k (w) : c`` with input
indices (negative = NOT, 0 = don't care), the output set ``k`` ≥ 1, weight ``0 ≤ w ≤ 1`` and
connection ``c`` (1 = AND, 2 = OR). Lines starting with ``%`` or ``#`` are comments.

Numbers: the system is evaluated as scikit-fuzzy evaluates it — every variable on the grid
``np.linspace(-1, 1, n_points)`` of its normalised range (``x / a``), inputs by linear
interpolation of the sampled sets, the output by scikit-fuzzy's upsampled piecewise-linear
centroid — not by MATLAB's ``evalfis`` (which sums over ``NumPoints`` = 101 output samples,
a difference of order 1/NumPoints² of the range). Membership functions are sampled in grid
*index* units, and a set parameter within 1e-6 of a grid step of a grid point is put on it
(as :func:`~pumactl.controllers.fuzzy.rules.membership_functions` does), so a triangle
written as ``[-1 -0.666666666666667 -0.333333333333333]`` has its vertex exactly on a grid
point and no 1e-16 round-off residue at its feet (which scikit-fuzzy would turn into a
spurious upsampling point, see :mod:`pumactl.controllers.fuzzy.rules`).
"""

from __future__ import annotations

import functools
import math
import os
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pumactl.controllers.fuzzy.engine import FuzzyEngine
from pumactl.controllers.fuzzy.fis_engine import FisEngine
from pumactl.controllers.fuzzy.rules import LABELS, N_POINTS, RuleTable, validate_n_points
from pumactl.controllers.fuzzy.skfuzzy_system import SkfuzzyEngine, memoized_control_system_class
from pumactl.io import read_regular_text

MF_TYPES: dict[str, int] = {"trimf": 3, "trapmf": 4, "gaussmf": 2, "gbellmf": 3}
"""Membership-function types accepted and their number of parameters (MATLAB's order)."""

AND_METHODS: tuple[str, ...] = ("min", "prod")
OR_METHODS: tuple[str, ...] = ("max", "probor")
IMP_METHODS: tuple[str, ...] = ("min",)
AGG_METHODS: tuple[str, ...] = ("max",)
DEFUZZ_METHODS: tuple[str, ...] = ("centroid", "bisector", "mom", "som", "lom")

MAX_FIS_RULES: int = 225
"""Most rules a ``.fis`` file may hold (the paper's has 49; 225 = every AND pair of two
variables of :data:`MAX_FIS_MFS` sets). The general engine evaluates the rules one by one
(vectorised over the joints): per control step of 6 joints it took 8.2 ms for 49 rules,
14 ms for 225, 33 ms for 625 and 163 ms for 4 900 (``scripts/fis_rule_cost.py``, a shared
2-core machine under load), so a 100 000-rule file would take seconds a step; a file beyond
the bound is refused before its rules are parsed."""
MAX_FIS_MFS: int = 15
"""Most membership functions of one variable (the paper's: 7)."""
MAX_FIS_BYTES: int = 1 << 20
"""Largest ``.fis`` file read [bytes] (the paper's is 2 kB)."""

SNAP_TOL_GRID_STEPS: float = 1e-6
"""A set parameter this close to a grid point (in grid steps) is put on the grid point."""


class FisError(ValueError):
    """A ``.fis`` file that cannot be read or is not a system the FLC can run.

    The message names the file and, where one is to blame, the line (``path:line: ...``).
    """


@dataclass(frozen=True)
class FisMF:
    """One membership function: ``name``, MATLAB ``kind`` and its ``params`` in the
    variable's physical units; ``line`` is where the file defines it."""

    name: str
    kind: str
    params: tuple[float, ...]
    line: int


@dataclass(frozen=True)
class FisVariable:
    """An input or output: its name, symmetric range ``[-half_width, half_width]`` and sets."""

    name: str
    half_width: float
    mfs: tuple[FisMF, ...]
    line: int


@dataclass(frozen=True)
class FisRule:
    """``IF e is A[i] <c> Δe is B[j] THEN u is C[k]`` with weight ``w``.

    ``antecedent``: 1-based set index per input, negative for NOT, 0 for "don't care";
    ``consequent``: 1-based output set; ``connection``: ``"and"`` or ``"or"``.
    """

    antecedent: tuple[int, int]
    consequent: int
    weight: float
    connection: str
    line: int


@dataclass(frozen=True)
class FisSystem:
    """A Mamdani system read from a ``.fis`` file (see the module notes for what is accepted).

    Attributes:
        name: the ``Name`` of ``[System]``.
        path: the file it was read from (absolute).
        and_method, or_method, imp_method, agg_method, defuzz_method: as in the file.
        inputs: the two inputs (error, error rate), in file order.
        output: the output.
        rules: the rules, in file order.
    """

    name: str
    path: str
    and_method: str
    or_method: str
    imp_method: str
    agg_method: str
    defuzz_method: str
    inputs: tuple[FisVariable, FisVariable]
    output: FisVariable
    rules: tuple[FisRule, ...]

    @property
    def scales(self) -> tuple[float, float, float]:
        """``(S_e [rad], S_de [rad/s], S_u [rad/s²])``: the half-widths of the ranges."""
        return (self.inputs[0].half_width, self.inputs[1].half_width, self.output.half_width)

    # ---------------------------------------------------------------- the paper's form

    def rule_table(self) -> RuleTable | None:
        """The 7×7 rule table when the fast engine can evaluate this system, else ``None``."""
        return self._paper_form[1]

    def fast_engine_error(self) -> str | None:
        """Why the closed-form fast engine cannot evaluate this system (``None``: it can)."""
        return self._paper_form[0]

    @functools.cached_property
    def _paper_form(self) -> tuple[str | None, RuleTable | None]:
        for what, want, got in (("AndMethod", "min", self.and_method),
                                ("ImpMethod", "min", self.imp_method),
                                ("AggMethod", "max", self.agg_method),
                                ("DefuzzMethod", "centroid", self.defuzz_method)):
            if got != want:
                return f"{what}={got!r} (the fast engine needs {want!r})", None
        orders = []
        for var in (*self.inputs, self.output):
            order = _uniform_triangles(var)
            if isinstance(order, str):
                return f"variable {var.name!r}: {order}", None
            orders.append(order)
        table: list[list[str | None]] = [[None] * 7 for _ in range(7)]
        for rule in self.rules:
            i, j = rule.antecedent
            if i <= 0 or j <= 0 or rule.connection != "and" or rule.weight != 1.0:
                return (f"line {rule.line}: the fast engine needs every rule as 'e is A AND "
                        f"de is B' with weight 1 (no NOT, no don't-care, no OR)"), None
            li, lj = orders[0][i - 1], orders[1][j - 1]
            if table[li][lj] is not None:
                return (f"line {rule.line}: a second rule for (e={LABELS[li]}, "
                        f"de={LABELS[lj]})"), None
            table[li][lj] = LABELS[orders[2][rule.consequent - 1]]
        missing = [(LABELS[i], LABELS[j]) for i in range(7) for j in range(7)
                   if table[i][j] is None]
        if missing:
            return (f"no rule for {len(missing)} of the 49 (e, de) pairs, e.g. "
                    f"e={missing[0][0]}, de={missing[0][1]} (the fast engine needs all 49)"), None
        return None, tuple(tuple(row) for row in table)  # type: ignore[arg-type]

    # ---------------------------------------------------------------- scikit-fuzzy

    def membership_arrays(self, var: FisVariable, n_points: int = N_POINTS,
                          ) -> dict[str, NDArray[np.float64]]:
        """``var``'s sets sampled on its normalised grid (see the module notes)."""
        import skfuzzy  # scikit-fuzzy is a slow import: only when it is used

        n = validate_n_points(n_points)
        index = np.arange(n, dtype=np.float64)
        out: dict[str, NDArray[np.float64]] = {}
        for mf in var.mfs:
            p = [_to_index(v, var.half_width, n) for v in mf.params]
            span = (n - 1) / (2.0 * var.half_width)  # grid steps per physical unit
            if mf.kind == "trimf":
                arr = skfuzzy.trimf(index, p)
            elif mf.kind == "trapmf":
                arr = skfuzzy.trapmf(index, p)
            elif mf.kind == "gaussmf":  # MATLAB [sigma c]; skfuzzy (x, mean, sigma)
                arr = skfuzzy.gaussmf(index, p[1], mf.params[0] * span)
            else:  # gbellmf [a b c]: 1 / (1 + |(x − c)/a|^(2b))
                arr = skfuzzy.gbellmf(index, mf.params[0] * span, mf.params[1], p[2])
            out[mf.name] = np.asarray(arr, dtype=np.float64)
        return out

    def control_system(self, n_points: int = N_POINTS, *, memoize_rule_order: bool = True,
                       ) -> Any:
        """The scikit-fuzzy ``ControlSystem`` of this file on normalised universes.

        Antecedents and consequent are named as in the file; AND/OR are the file's methods
        (``np.fmin``/``np.multiply``, ``np.fmax``/:func:`probor`), NOT is ``1 − μ``, a rule
        weight scales its activation (scikit-fuzzy's ``term % weight``), implication is
        min and aggregation max (scikit-fuzzy's only ones), the output is defuzzified with
        the file's method.

        Args:
            n_points: grid size of every universe (see
                :func:`~pumactl.controllers.fuzzy.rules.validate_n_points`).
            memoize_rule_order: resolve the rule order once (bit-identical results, see
                :func:`~pumactl.controllers.fuzzy.skfuzzy_system.build_control_system`).
        """
        from skfuzzy import control as ctrl  # scikit-fuzzy is a slow import: only when it is used

        universe = np.linspace(-1.0, 1.0, validate_n_points(n_points))
        variables = []
        for var, kind in ((self.inputs[0], ctrl.Antecedent), (self.inputs[1], ctrl.Antecedent),
                          (self.output, ctrl.Consequent)):
            v = kind(universe, var.name)
            for name, arr in self.membership_arrays(var, n_points).items():
                v[name] = arr
            variables.append(v)
        e, de, u = variables
        if isinstance(u, ctrl.Consequent):
            u.defuzzify_method = self.defuzz_method
        and_func = np.fmin if self.and_method == "min" else np.multiply
        or_func = np.fmax if self.or_method == "max" else probor
        rules = []
        for r in self.rules:
            terms = []
            for var, fvar, k in ((self.inputs[0], e, r.antecedent[0]),
                                 (self.inputs[1], de, r.antecedent[1])):
                if k != 0:
                    term = fvar[var.mfs[abs(k) - 1].name]
                    terms.append(~term if k < 0 else term)
            antecedent = terms[0] if len(terms) == 1 else (
                terms[0] & terms[1] if r.connection == "and" else terms[0] | terms[1])
            consequent = u[self.output.mfs[r.consequent - 1].name]
            if r.weight != 1.0:
                consequent = consequent % r.weight
            rules.append(ctrl.Rule(antecedent, consequent, label=f"line {r.line}",
                                   and_func=and_func, or_func=or_func))
        cls = memoized_control_system_class() if memoize_rule_order else ctrl.ControlSystem
        return cls(rules)

    def engine(self, kind: str = "fast", n_points: int = N_POINTS, *,
               n_joints: int = 6) -> Any:
        """An engine (``evaluate(e_norm, de_norm, out=None)``) for this system.

        Args:
            kind: ``"fast"``: the closed-form
                :class:`~pumactl.controllers.fuzzy.engine.FuzzyEngine` when the file has the
                paper's form (:meth:`fast_engine_error` is ``None``), else the vectorised
                :class:`~pumactl.controllers.fuzzy.fis_engine.FisEngine` (scikit-fuzzy's
                steps in NumPy); ``"skfuzzy"``: scikit-fuzzy itself on
                :meth:`control_system` (the reference; milliseconds per call).
            n_points: universe grid size.
            n_joints: lanes per call.

        Raises:
            ValueError: an unknown ``kind``.
        """
        if kind == "fast":
            if self.fast_engine_error() is None:
                return FuzzyEngine(self.rule_table(), n_points, n_joints=n_joints)
            return FisEngine(self, n_points, n_joints=n_joints)
        if kind == "skfuzzy":
            return SkfuzzyEngine(n_points=n_points, n_joints=n_joints, fis=self)
        raise ValueError(f"engine must be 'fast' or 'skfuzzy', got {kind!r}")


def probor(a: Any, b: Any) -> Any:
    """Probabilistic OR, ``a + b − a·b`` (MATLAB's ``probor``)."""
    return np.asarray(a) + np.asarray(b) - np.asarray(a) * np.asarray(b)


def _to_index(value: float, half_width: float, n: int) -> float:
    """A location in physical units → grid index units, snapped to a near grid point."""
    x = (value / half_width + 1.0) * (n - 1) / 2.0
    r = round(x)
    return float(r) if abs(x - r) <= SNAP_TOL_GRID_STEPS else x


def _uniform_triangles(var: FisVariable) -> list[int] | str:
    """Label index (0 = NB .. 6 = PB) of each set of ``var``, or why it is not the paper's
    7 uniform triangles."""
    if len(var.mfs) != 7:
        return f"{len(var.mfs)} sets (the fast engine needs 7)"
    order = []
    for mf in var.mfs:
        if mf.kind != "trimf":
            return f"set {mf.name!r} (line {mf.line}) is {mf.kind} (the fast engine needs trimf)"
        a, b, c = (v / var.half_width for v in mf.params)
        k = round((b + 1.0) * 3.0)
        want = (max(-1.0, (k - 4) / 3.0), (k - 3) / 3.0, min(1.0, (k - 2) / 3.0))
        tol = SNAP_TOL_GRID_STEPS * 2.0 / (N_POINTS - 1)
        if not all(abs(x - y) <= tol for x, y in zip((a, b, c), want, strict=True)):
            return (f"set {mf.name!r} (line {mf.line}) is not one of the 7 uniform triangles "
                    f"at -1, -2/3, ..., 1 of the normalised range")
        order.append(k)
    if sorted(order) != list(range(7)):
        return "two sets share a vertex"
    return order


# --------------------------------------------------------------------------- the parser

_SECTION_RE = re.compile(r"^\[(System|Input\d+|Output\d+|Rules)\]$")
_MF_RE = re.compile(r"^MF(\d+)\s*=\s*'([^']*)'\s*:\s*'([^']*)'\s*,\s*\[([^\]]*)\]$")
_RULE_RE = re.compile(
    r"^((?:-?\d+\s*)+),\s*((?:-?\d+\s*)+)\(\s*([^)]*)\)\s*:\s*(\d+)$")


def load_fis(path: str | os.PathLike) -> FisSystem:
    """Read a MATLAB Fuzzy Logic Toolbox ``.fis`` text file.

    Args:
        path: the file (``writeFIS`` format; see the module notes for what is accepted).

    Returns:
        The :class:`FisSystem`.

    Raises:
        FisError: (a ``ValueError``) the file cannot be read, or a line is malformed or
            names something outside what the FLC runs; the message is ``path:line: what was
            wrong, what was expected``.
    """
    path = os.path.abspath(os.fspath(path))
    try:  # a regular file of bounded size only: a FIFO would block, /dev/zero fill memory
        text = read_regular_text(path, "the .fis file", limit=MAX_FIS_BYTES)
    except ValueError as exc:
        raise FisError(str(exc)) from None
    return _Parser(path, text).system()


class _Parser:
    max_rules: int = MAX_FIS_RULES

    def __init__(self, path: str, text: str) -> None:
        self.path = path
        self.sections: dict[str, tuple[int, list[tuple[int, str]]]] = {}
        current: list[tuple[int, str]] | None = None
        for number, raw in enumerate(text.splitlines(), start=1):
            line = raw.strip()
            if not line or line[0] in "%#":
                continue
            m = _SECTION_RE.match(line)
            if m:
                name = m.group(1)
                if name in self.sections:
                    self.fail(number, f"section [{name}] appears twice")
                current = []
                self.sections[name] = (number, current)
            elif current is None:
                # the file may be anything (a --params file names it): say where, and never
                # quote what another file holds
                self.fail(number, "is not a .fis file: the first line that is not blank or a "
                                  "comment must be a section like [System]")
            elif line.startswith("["):
                self.fail(number, f"unknown section {line!r} (expected [System], [InputN], "
                                  f"[OutputN] or [Rules])")
            else:
                current.append((number, line))

    def fail(self, line: int | None, message: str) -> None:
        where = f"{self.path}:{line}" if line else self.path
        raise FisError(f"{where}: {message}")

    def section(self, name: str) -> tuple[int, list[tuple[int, str]]]:
        if name not in self.sections:
            self.fail(None, f"no [{name}] section")
        return self.sections[name]

    def keys(self, name: str) -> tuple[int, dict[str, tuple[int, str]], list[tuple[int, str]]]:
        """``key=value`` lines of a section (value text), and its MF lines apart."""
        start, lines = self.section(name)
        keys: dict[str, tuple[int, str]] = {}
        mfs: list[tuple[int, str]] = []
        for number, line in lines:
            if re.match(r"^MF\d+\s*=", line):
                mfs.append((number, line))
                continue
            key, eq, value = line.partition("=")
            key = key.strip()
            if not eq or not re.fullmatch(r"[A-Za-z]+", key):
                self.fail(number, f"[{name}]: {line!r} is not a key=value line")
            if key in keys:
                self.fail(number, f"[{name}]: {key} is given twice (first on line "
                                  f"{keys[key][0]})")
            keys[key] = (number, value.strip())
        return start, keys, mfs

    def get(self, section: str, keys: dict[str, tuple[int, str]], start: int, key: str,
            ) -> tuple[int, str]:
        if key not in keys:
            self.fail(start, f"[{section}] has no {key}=")
        return keys[key]

    def string(self, section: str, keys: dict, start: int, key: str) -> tuple[int, str]:
        number, value = self.get(section, keys, start, key)
        if len(value) < 2 or value[0] != "'" or value[-1] != "'":
            self.fail(number, f"{key} must be a quoted string like {key}='...', got {value!r}")
        return number, value[1:-1]

    def integer(self, section: str, keys: dict, start: int, key: str) -> tuple[int, int]:
        number, value = self.get(section, keys, start, key)
        if not re.fullmatch(r"\d+", value):
            self.fail(number, f"{key} must be a non-negative integer, got {value!r}")
        return number, int(value)

    def method(self, keys: dict, start: int, key: str, valid: tuple[str, ...],
               why: str = "") -> str:
        number, value = self.string("System", keys, start, key)
        if value not in valid:
            self.fail(number, f"{key}={value!r} is not supported; expected one of "
                              f"{', '.join(repr(v) for v in valid)}{why}")
        return value

    def numbers(self, number: int, what: str, text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(t) for t in text.replace(",", " ").split())
        except ValueError:
            self.fail(number, f"{what}: {text!r} is not a list of numbers")
        if not all(math.isfinite(v) for v in values):
            self.fail(number, f"{what}: every number must be finite, got {text!r}")
        return values

    def system(self) -> FisSystem:
        start, keys, stray = self.keys("System")
        if stray:
            self.fail(stray[0][0], "an MF line in [System] (MF lines belong to [InputN] or "
                                   "[OutputN])")
        _, name = self.string("System", keys, start, "Name")
        number, kind = self.string("System", keys, start, "Type")
        if kind.lower() != "mamdani":
            self.fail(number, f"Type={kind!r} is not supported; expected 'mamdani' (the FLC "
                              f"is a Mamdani system)")
        number, n_in = self.integer("System", keys, start, "NumInputs")
        if n_in != 2:
            self.fail(number, f"NumInputs={n_in}; the FLC takes 2 inputs (the error e and "
                              f"its rate de, in that order)")
        number, n_out = self.integer("System", keys, start, "NumOutputs")
        if n_out != 1:
            self.fail(number, f"NumOutputs={n_out}; the FLC has 1 output (u)")
        rules_line, n_rules = self.integer("System", keys, start, "NumRules")
        if n_rules > self.max_rules:  # up front: the engine's cost grows with the rules
            self.fail(rules_line, f"NumRules={n_rules}; at most {MAX_FIS_RULES} rules are run "
                                  f"(every AND pair of 2 inputs of {MAX_FIS_MFS} sets)")
        sk = "; scikit-fuzzy's Mamdani inference clips (min) and aggregates by max"
        methods = (self.method(keys, start, "AndMethod", AND_METHODS),
                   self.method(keys, start, "OrMethod", OR_METHODS),
                   self.method(keys, start, "ImpMethod", IMP_METHODS, sk),
                   self.method(keys, start, "AggMethod", AGG_METHODS, sk),
                   self.method(keys, start, "DefuzzMethod", DEFUZZ_METHODS))
        extra = [s for s in self.sections if s not in ("System", "Input1", "Input2", "Output1",
                                                       "Rules")]
        if extra:
            self.fail(self.sections[extra[0]][0], f"section [{extra[0]}] does not match "
                                                  f"NumInputs=2, NumOutputs=1")
        inputs = (self.variable("Input1"), self.variable("Input2"))
        output = self.variable("Output1")
        names = [v.name for v in (*inputs, output)]
        if len(set(names)) != 3:
            self.fail(output.line, f"the variables must have different names, got {names}")
        rules = self.rules(inputs, output, n_rules, rules_line)
        return FisSystem(name, self.path, *methods, inputs, output, rules)

    def variable(self, section: str) -> FisVariable:
        start, keys, mf_lines = self.keys(section)
        _, name = self.string(section, keys, start, "Name")
        if not name:
            self.fail(start, f"[{section}]: Name must not be empty")
        number, text = self.get(section, keys, start, "Range")
        m = re.fullmatch(r"\[([^\]]*)\]", text)
        rng = self.numbers(number, "Range", m.group(1)) if m else ()
        if len(rng) != 2:
            self.fail(number, f"Range must be two numbers like Range=[-1 1], got {text!r}")
        lo, hi = rng
        if not lo < hi:
            self.fail(number, f"Range=[{lo:g} {hi:g}]: the lower bound must be below the upper")
        if abs(lo + hi) > 1e-12 * (hi - lo):
            self.fail(number, f"Range=[{lo:g} {hi:g}] is not symmetric; the FLC needs "
                              f"[-a a] (zero error at the centre of the universe)")
        half = (hi - lo) / 2.0
        count_line, count = self.integer(section, keys, start, "NumMFs")
        if count > MAX_FIS_MFS:
            self.fail(count_line, f"[{section}]: NumMFs={count}; at most {MAX_FIS_MFS} "
                                  f"membership functions per variable are run")
        mfs: list[FisMF] = []
        for number, line in mf_lines:
            m = _MF_RE.match(line)
            if not m:
                self.fail(number, f"[{section}]: {line!r} is not an MF line like "
                                  f"MF1='NB':'trimf',[-1 -1 -0.5]")
            index, mf_name, mf_kind, params_text = m.groups()
            if int(index) != len(mfs) + 1:
                self.fail(number, f"[{section}]: MF{index} out of order (expected "
                                  f"MF{len(mfs) + 1})")
            if not mf_name:
                self.fail(number, f"[{section}]: MF{index} has an empty name")
            if mf_name in (f.name for f in mfs):
                self.fail(number, f"[{section}]: the set name {mf_name!r} is used twice")
            if mf_kind not in MF_TYPES:
                self.fail(number, f"[{section}]: membership function type {mf_kind!r} is not "
                                  f"supported; expected one of {', '.join(MF_TYPES)}")
            params = self.numbers(number, f"MF{index} parameters", params_text)
            self.check_mf(number, mf_kind, params, half)
            mfs.append(FisMF(mf_name, mf_kind, params, number))
        if count != len(mfs):
            self.fail(count_line, f"[{section}]: NumMFs={count} but {len(mfs)} MF lines follow")
        if not mfs:
            self.fail(count_line, f"[{section}]: no membership functions")
        return FisVariable(name, half, tuple(mfs), start)

    def check_mf(self, number: int, kind: str, p: tuple[float, ...], half: float) -> None:
        want = MF_TYPES[kind]
        if len(p) != want:
            self.fail(number, f"{kind} takes {want} parameters, got {len(p)}")
        if kind in ("trimf", "trapmf") and list(p) != sorted(p):
            self.fail(number, f"{kind} parameters must be non-decreasing, got {list(p)}")
        if kind == "trimf" and p[0] == p[2]:
            self.fail(number, f"trimf [{p[0]:g} {p[1]:g} {p[2]:g}] has zero width")
        if kind == "gaussmf" and not p[0] > 0:
            self.fail(number, f"gaussmf [sigma c] needs sigma > 0, got {p[0]:g}")
        if kind == "gbellmf" and not (p[0] > 0 and p[1] > 0):
            self.fail(number, f"gbellmf [a b c] needs a > 0 and b > 0, got {list(p)}")
        centre = {"trimf": p[1], "trapmf": p[1], "gaussmf": p[-1], "gbellmf": p[-1]}[kind]
        if abs(centre) > half * (1 + 1e-12):
            self.fail(number, f"{kind} centre {centre:g} lies outside the range "
                              f"[{-half:g} {half:g}]")

    def rules(self, inputs: tuple[FisVariable, FisVariable], output: FisVariable,
              n_rules: int, n_rules_line: int) -> tuple[FisRule, ...]:
        start, lines = self.section("Rules")
        rules: list[FisRule] = []
        for number, line in lines:
            m = _RULE_RE.match(line)
            if not m:
                self.fail(number, f"[Rules]: {line!r} is not a rule line like '1 2, 3 (1) : 1' "
                                  f"(input sets, output set (weight) : connection)")
            ante = [int(t) for t in m.group(1).split()]
            cons = [int(t) for t in m.group(2).split()]
            if len(ante) != 2 or len(cons) != 1:
                self.fail(number, f"[Rules]: a rule needs 2 input indices and 1 output index, "
                                  f"got {len(ante)} and {len(cons)}")
            for var, k in zip(inputs, ante, strict=True):
                if abs(k) > len(var.mfs):
                    self.fail(number, f"[Rules]: input {var.name!r} has {len(var.mfs)} sets, "
                                      f"the rule names set {k}")
            if ante == [0, 0]:
                self.fail(number, "[Rules]: a rule must name at least one input set")
            if not 1 <= cons[0] <= len(output.mfs):
                self.fail(number, f"[Rules]: the output set must be 1..{len(output.mfs)} (no "
                                  f"NOT, no empty consequent), got {cons[0]}")
            weight = self.numbers(number, "rule weight", m.group(3))
            if len(weight) != 1 or not 0.0 <= weight[0] <= 1.0:
                self.fail(number, f"[Rules]: the weight must be one number in [0, 1], got "
                                  f"{m.group(3)!r}")
            connection = {"1": "and", "2": "or"}.get(m.group(4))
            if connection is None:
                self.fail(number, f"[Rules]: the connection must be 1 (AND) or 2 (OR), got "
                                  f"{m.group(4)}")
            rules.append(FisRule((ante[0], ante[1]), cons[0], weight[0], connection, number))
        if len(rules) != n_rules:
            self.fail(n_rules_line, f"NumRules={n_rules} but [Rules] (line {start}) holds "
                                    f"{len(rules)}")
        if not rules:
            self.fail(start, "[Rules] is empty")
        return tuple(rules)


__all__ = ["FisError", "FisMF", "FisRule", "FisSystem", "FisVariable", "load_fis", "probor"]
