"""Mutation testing of pumactl's core modules: would the tests notice a one-token bug?

Each *mutant* is a copy of the package with one small change (``<`` → ``<=``, ``+`` → ``-``,
``0.5`` → ``1.0``, ``and`` → ``or``, a call statement deleted, ...). A mutant is *killed* when
the tests that cover its module fail (or time out); it *survives* when they pass. A surviving
mutant is either a missing test or an *equivalent* mutant (the change cannot alter behaviour,
or only alters what no test can observe, e.g. a progress bar); the equivalent ones are listed
in :data:`EQUIVALENT` below with the reason, everything else that survives is a gap to close.

    nice -n 15 .venv/bin/python scripts/mutation.py --json run.json --out docs/mutation-report.md
    nice -n 15 .venv/bin/python scripts/mutation.py --rev 76487a5 --json /tmp/before.json
    nice -n 15 .venv/bin/python scripts/mutation.py --before /tmp/before.json \
        --out docs/mutation-report.md        # report with a "before" column
    .venv/bin/python scripts/mutation.py --list --module pumactl/metrics.py   # no test runs

Why a script of our own rather than mutmut or cosmic-ray (both are on PyPI): the run has to
fit a shared 2-core machine, so (1) each module is tested only with the test files that cover
it (:data:`TARGETS`), stopping at the first failure; (2) mutants are *sampled* per module with
a stable hash (``--max-per-module``), so a rerun on unchanged code picks the same mutants and
before/after kill rates compare like with like; (3) only the parts of a module the issue is
about are mutated (e.g. the verdict and figure selection of ``reproduce.py``, not its file
plumbing); (4) equivalent mutants are kept here, in the repository, with their reasons,
keyed by function and source text so they survive unrelated edits. mutmut 3 rewrites every
function into a trampoline in a ``mutants/`` copy and runs the whole suite per mutant;
cosmic-ray needs a session database and a config per module; neither gives (1)-(4) without
as much glue as this file. The mutation operators are the usual ones (see :func:`_mutations`).

The mutants run in a throw-away copy of the repository (``git ls-files`` of the work tree, or
``git archive`` of ``--rev``) with ``PYTHONPATH`` pointing at the copy, so the work tree is
never modified. It is slow (minutes per module) and runs outside CI; its last report is
committed as ``docs/mutation-report.md``.
"""

from __future__ import annotations

import argparse
import ast
import copy
import datetime as _dt
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# module -> (scope, tests, cap). scope: names of top-level functions, classes ("Class" or
# "Class.method") or module-level assignments to mutate; None = the whole module. tests: the
# test files that cover it, most specific (and fastest) first. cap: at most this many sampled
# mutants (None: --max-per-module), for the modules whose tests are slow.
_CTL = ("tests/test_laws.py", "tests/test_control.py")
_FUZ = ("tests/test_fuzzy_law.py", "tests/test_fuzzy.py")
TARGETS: dict[str, tuple[tuple[str, ...] | None, tuple[str, ...], int | None]] = {
    "pumactl/metrics.py": (None, ("tests/test_metrics.py", "tests/test_control.py"), None),
    "pumactl/scenarios.py": (None, ("tests/test_scenarios.py", "tests/test_control.py"), None),
    "pumactl/controllers/linear.py": (None, _CTL, None),
    "pumactl/controllers/fpid.py": (None, ("tests/test_fpid.py", "tests/test_control.py",
                                           "tests/test_registry.py"),
                                    12),
    "pumactl/controllers/ctc.py": (None, _CTL, None),
    "pumactl/controllers/fuzzy/rules.py": (None, _FUZ, 5),
    "pumactl/controllers/fuzzy/engine.py": (None, _FUZ, 6),
    "pumactl/controllers/fuzzy/law.py": (None, _FUZ, 5),
    "pumactl/sim/setup.py": (None, ("tests/test_simulate.py", "tests/test_control.py",
                                    "tests/test_scenarios.py",
                                    "tests/test_readme.py"), None),
    "pumactl/sim/serial.py": (None, ("tests/test_simulate.py", "tests/test_control.py",
                                     "tests/test_scenarios.py",
                                     "tests/test_readme.py"), None),
    "pumactl/sim/guards.py": (None, ("tests/test_simulate.py", "tests/test_hardening.py"), None),
    "pumactl/model.py": (None, ("tests/test_model_payload.py", "tests/test_model.py",
                                "tests/test_dynamics.py"), None),
    "pumactl/io.py": (None, ("tests/test_io.py", "tests/test_cli.py"), None),
    "pumactl/reproduce.py": (("verdict", "FIGURES", "CONTROLLERS", "_large_error_gain_ratio"),
                             ("tests/test_reproduce.py", "tests/test_plots.py"), None),
    "pumactl/perf.py": (("TARGETS", "run_perf"), ("tests/test_perf.py",), 10),
    # the sweep store; until 35f1dad (the committed report) it was part of pumactl/sweep.py
    "pumactl/sweep/store.py": (None, ("tests/test_sweep_store.py", "tests/test_sweep.py"), 12),
}
"""Module → (what to mutate, the test files that cover it, fastest and most specific first)."""

# The hand-made changes of issue 13 that the suite of 2026-12-14 did not notice: always run,
# never sampled. (module, what, old text, new text); the old text occurs once in the module.
ISSUE_MUTANTS: tuple[tuple[str, str, str, str], ...] = (
    ("pumactl/io.py", "atomic_write_bytes writes straight to the target",
     'with atomic_path(path) as tmp, open(tmp, "wb") as fh:', 'with open(path, "wb") as fh:'),
    ("pumactl/io.py", "atomic_path leaves its temporary file behind on failure",
     "tmp.unlink()", "pass"),
    ("pumactl/metrics.py", "IAE doubled (the trapezoid's 0.5 dropped)",
     "0.5 * (abs_e[1:] + abs_e[:-1])", "1.0 * (abs_e[1:] + abs_e[:-1])"),
    ("pumactl/metrics.py", "steady-state window 0.5 s -> 1.0 s",
     "STEADY_WINDOW_S = 0.5", "STEADY_WINDOW_S = 1.0"),
    ("pumactl/reproduce.py", "verdict comparison flipped", "win = f < best", "win = f > best"),
    ("pumactl/reproduce.py", "paper figures plot joint 4 instead of joint 5",
     "plots.plot_joint_tracking(results[(c, scen)], path, joint=4,",
     "plots.plot_joint_tracking(results[(c, scen)], path, joint=3,"),
    # the issue's 1.5 -> 15; the limit is 1.4 since main 8f5f0bf
    ("pumactl/perf.py", "target limit x10 (1.4 -> 14)",
     '("pd_ctc/floor_ctc", "ratio", "<=", 1.4)', '("pd_ctc/floor_ctc", "ratio", "<=", 14.0)'),
    ("pumactl/scenarios.py", "sine disturbance frequency halved",
     "2.0 * np.pi * self.frequency_hz", "np.pi * self.frequency_hz"),
)

# Surviving mutants that cannot be killed, with the reason. Key: see Mutant.key.
EQUIVALENT: dict[str, str] = {
    "pumactl/metrics.py:compute_metrics: compare: t >= t[-1] - window - 1e-12 -> "
    "(t > t[-1] - window - 1e-12) #1":
        "differs only for a sample exactly 1e-12 s before the window's start; pumactl's time "
        "grids are multiples of dt ≥ 1 µs, so no sample is there",
    "pumactl/metrics.py:compute_metrics: constant: 1e-12 -> (2e-12) #1":
        "the tolerance only absorbs the rounding of t (~1e-15 s); any value between that and "
        "dt selects the same samples",
    "pumactl/metrics.py:compute_metrics: compare: window > 0 -> (window >= 0) #1":
        "with no hold both branches select the last sample only (t ≥ t[-1] − 1e-12 is the "
        "last sample when dt > 1e-12 s)",
    "pumactl/metrics.py:torque_chatter: constant: 1 -> (2) #2":
        "untestable: padlen min(n − 2, 18) instead of min(n − 1, 18) changes only the edge "
        "padding of 16–18-sample runs, where no hand-computed value exists",
    "pumactl/metrics.py:compute_metrics: constant: 1 -> (2) #6":
        "len(t) > 2 instead of > 1: a 2-sample run passes the placeholder spacing 1.0, but "
        "torque_chatter returns zeros below 16 samples whatever the spacing",
    "pumactl/metrics.py:compute_metrics: constant: 1.0 -> (2.0) #1":
        "the placeholder spacing of a 1-sample run; torque_chatter returns zeros below 16 "
        "samples whatever the spacing",
    "pumactl/controllers/fpid.py:FuzzyPIDLaw._set_integral: compare: self.ki > 0 -> "
    "(self.ki >= 0) #2":
        "the inner np.where only keeps ki = 0 out of the division; with it mutated the "
        "division gives inf (warning silenced by errstate) and the outer np.where, unchanged, "
        "picks inf for ki = 0 anyway",
    "pumactl/sim/setup.py:reference: compare: time_s <= duration_s + 1e-12 -> "
    "(time_s < duration_s + 1e-12) #1":
        "differs only for a sample exactly 1e-12 s after the end of the move; the time grid "
        "is a multiple of dt ≥ 1 µs",
    "pumactl/sim/serial.py:run_loop: arith: n_steps + 1 -> (n_steps - 1) #1":
        "untestable: the last check then skips the plant states after the last two steps, "
        "but a state gone non-finite there leaves data.qacc non-finite or MuJoCo's warning "
        "counters set, which the check reads whatever the row range (it still raises)",
    "pumactl/sim/serial.py:run_loop: arith: n_steps - CHECK_EVERY -> "
    "(n_steps + CHECK_EVERY) #1":
        "untestable: the last check then reads no state rows, but a divergence in the last "
        "partial block also leaves data.qacc non-finite or MuJoCo's warning counters set, "
        "which the check reads whatever the row range (MuJoCo warns on any NaN, inf or huge "
        "qpos, qvel or qacc)",
    "pumactl/reproduce.py:_large_error_gain_ratio: constant: 3.0 -> (6.0) #1":
        "the paper surface's secant gain f(x, 0)/x is the same at x = 1/6 and 1/3 "
        "(0.66446, equal to 1e-15): f is linear in e there, so the quoted ratio is too",
    "pumactl/perf.py:run_perf: constant: 0 -> (1) #3":
        "the warm-up's round index: the only variant that reads it (flc_skfuzzy) is warmed "
        "up by its own branch, every other variant's lambda ignores it",
    "pumactl/model.py:_add_payload_body: constant: True -> (False) #1":
        "explicitinertial: MuJoCo 4.0.1 compiles the body's given mass and inertia the same "
        "with or without the flag (checked: 6 kg, zero inertia either way)",
    "pumactl/model.py:_add_payload_body: constant: 0.45 -> (0.9) #1":
        "cosmetic: a colour channel of the payload's visual block",
    "pumactl/controllers/fuzzy/law.py:FuzzyLaw.matching_pd: constant: True -> (False) #3":
        "the e_scale check is repeated: FuzzyLaw(e_scale, …) on the next line refuses a "
        "non-positive e_scale with the same message",
    "pumactl/perf.py:run_perf: compare: value >= limit -> (value > limit) #1":
        "differs only when a measured timing equals its limit exactly; timings are not "
        "reproducible, so no test can construct that case",
    "pumactl/controllers/fuzzy/skfuzzy_system.py:SkfuzzyEngine.__init__: constant: "
    "False -> (True) #1":
        "ControlSystemSimulation(cache=True) memoizes outputs by input, so it returns the "
        "same numbers; only memory use differs",
}


@dataclass
class Mutant:
    module: str
    qualname: str
    line: int
    op: str
    original: str
    mutated: str
    occurrence: int
    start: int  # byte offsets of the replaced span in the module's source
    end: int
    replacement: str

    @property
    def key(self) -> str:
        """Stable name: module, function, the change, and which occurrence of it there."""
        return (f"{self.module}:{self.qualname}: {self.op}: {self.original} -> "
                f"{self.mutated} #{self.occurrence}")


_CMP_SWAP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt,
             ast.Eq: ast.NotEq, ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is,
             ast.In: ast.NotIn, ast.NotIn: ast.In}
_BIN_SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
             ast.FloorDiv: ast.Div, ast.Pow: ast.Mult, ast.Mod: ast.FloorDiv}


def _mutations(node: ast.AST) -> list[tuple[str, ast.AST | None]]:
    """The mutated versions of one node: ``(operator name, new node or None = pass)``."""
    out: list[tuple[str, ast.AST | None]] = []
    if isinstance(node, ast.Compare):
        for i, op in enumerate(node.ops):
            if type(op) in _CMP_SWAP:
                new = copy.deepcopy(node)
                new.ops[i] = _CMP_SWAP[type(op)]()
                out.append(("compare", new))
    elif isinstance(node, (ast.BinOp, ast.AugAssign)) and type(node.op) in _BIN_SWAP:
        new = copy.deepcopy(node)
        new.op = _BIN_SWAP[type(node.op)]()
        out.append(("arith", new))
    elif isinstance(node, ast.BoolOp):
        new = copy.deepcopy(node)
        new.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        out.append(("boolean", new))
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.Not)):
        out.append(("drop-unary", copy.deepcopy(node.operand)))
    elif isinstance(node, ast.Constant) and not isinstance(node.value, str | bytes):
        v = node.value
        if isinstance(v, bool):
            out.append(("constant", ast.Constant(not v)))
        elif isinstance(v, int):
            out.append(("constant", ast.Constant(v + 1)))
        elif isinstance(v, float):
            out.append(("constant", ast.Constant(v * 2.0 if v != 0.0 else 1.0)))
    elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
        out.append(("delete-call", None))
    return out


def _skip_children(node: ast.AST) -> list[ast.AST]:
    """Sub-trees never mutated: annotations, messages, f-strings, docstrings."""
    skip: list[ast.AST] = []
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        if node.returns is not None:
            skip.append(node.returns)
        for a in (*node.args.args, *node.args.kwonlyargs, *node.args.posonlyargs,
                  node.args.vararg, node.args.kwarg):
            if a is not None and a.annotation is not None:
                skip.append(a.annotation)
    if isinstance(node, ast.AnnAssign):
        skip.append(node.annotation)
    if isinstance(node, (ast.Raise, ast.JoinedStr, ast.Assert)):
        skip.append(node)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
            node.func.attr in {"warn", "write_progress", "set_postfix", "set_description"}:
        skip.append(node)
    return skip


def _line_offsets(src: bytes) -> list[int]:
    offsets = [0]
    for line in src.splitlines(keepends=True):
        offsets.append(offsets[-1] + len(line))
    return offsets


def _scope_nodes(tree: ast.Module, scope: tuple[str, ...] | None) -> list[tuple[str, ast.AST]]:
    """(qualname, node) of the top-level items to mutate."""
    items: list[tuple[str, ast.AST]] = []
    for node in tree.body:
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            continue  # docstring
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            continue
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = node.name
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            name = ",".join(t.id for t in targets if isinstance(t, ast.Name)) or "<assign>"
            if name in {"__all__"}:
                continue
        else:
            name = "<module>"
        if isinstance(node, ast.ClassDef) and scope is not None and name not in scope:
            for sub in node.body:
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                        f"{name}.{sub.name}" in scope:
                    items.append((f"{name}.{sub.name}", sub))
            continue
        if scope is None or name in scope:
            items.append((name, node))
    return items


def _is_docstring(node: ast.AST, parent: ast.AST | None) -> bool:
    return (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str))


def collect(module: str, scope: tuple[str, ...] | None, root: Path = ROOT) -> list[Mutant]:
    """Every mutant of ``module`` (a path relative to ``root``) within ``scope``."""
    src = (root / module).read_bytes()
    tree = ast.parse(src)
    offsets = _line_offsets(src)
    mutants: list[Mutant] = []
    seen: dict[tuple[str, str, str, str], int] = {}
    for qualname, top in _scope_nodes(tree, scope):
        skipped: set[int] = set()
        stack: list[tuple[ast.AST, str]] = [(top, qualname)]
        while stack:
            node, qn = stack.pop()
            if id(node) in skipped:
                continue
            if _is_docstring(node, None):
                continue
            for s in _skip_children(node):
                skipped.add(id(s))
            if id(node) in skipped:
                continue
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) \
                    and node is not top:
                qn = f"{qn}.{node.name}"
            if hasattr(node, "lineno") and getattr(node, "end_lineno", None) is not None:
                start = offsets[node.lineno - 1] + node.col_offset
                end = offsets[node.end_lineno - 1] + node.end_col_offset
                original = src[start:end].decode("utf-8")
                for op, new in _mutations(node):
                    if new is None:
                        text = "pass"
                    elif isinstance(node, ast.AugAssign):
                        text = ast.unparse(new)
                    else:
                        text = f"({ast.unparse(new)})"
                    short_o = " ".join(original.split())
                    short_m = " ".join(text.split())
                    if len(short_o) > 80:
                        short_o = short_o[:77] + "..."
                    if len(short_m) > 80:
                        short_m = short_m[:77] + "..."
                    sig = (qn, op, short_o, short_m)
                    seen[sig] = seen.get(sig, 0) + 1
                    mutants.append(Mutant(module, qn, node.lineno, op, short_o, short_m,
                                          seen[sig], start, end, text))
            children = list(ast.iter_child_nodes(node))
            stack.extend((c, qn) for c in reversed(children))
    # Python rejects some splices (e.g. "pass" where an expression is needed): drop them.
    valid = []
    for m in mutants:
        try:
            ast.parse(apply(src, m))
        except SyntaxError:
            continue
        valid.append(m)
    return valid


def issue_mutants(module: str, root: Path = ROOT) -> list[Mutant]:
    """The :data:`ISSUE_MUTANTS` of ``module`` as mutants (skipped if the text moved)."""
    src = (root / module).read_bytes()
    out = []
    for mod, what, old, new in ISSUE_MUTANTS:
        if mod != module or src.count(old.encode()) != 1:
            continue
        start = src.index(old.encode())
        line = src[:start].count(b"\n") + 1
        out.append(Mutant(module, f"issue 13: {what}", line, "issue", old, new, 1, start,
                          start + len(old.encode()), new))
    return out


def apply(src: bytes, m: Mutant) -> bytes:
    return src[:m.start] + m.replacement.encode("utf-8") + src[m.end:]


def sample(mutants: list[Mutant], n: int | None, seed: str) -> list[Mutant]:
    """At most ``n`` mutants, chosen by a hash of their key (stable across runs)."""
    if n is None or len(mutants) <= n:
        return mutants
    ranked = sorted(mutants, key=lambda m: hashlib.sha1(f"{seed}|{m.key}".encode()).hexdigest())
    return sorted(ranked[:n], key=lambda m: (m.line, m.start, m.key))


def _copy_tree(dest: Path, rev: str | None) -> str:
    """Copy the repository (work tree, or commit ``rev``) to ``dest``; return its commit."""
    if rev is None:
        files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"],
                               cwd=ROOT, check=True, capture_output=True).stdout
        for name in files.decode().split("\0"):
            if not name or not (ROOT / name).is_file():
                continue
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, check=True,
                               capture_output=True, text=True).stdout.strip()
        return head + ("+uncommitted changes" if dirty else "")
    archive = subprocess.run(["git", "archive", rev], cwd=ROOT, check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout.strip()


def _pytest(copy_root: Path, tests: list[str], timeout: float) -> tuple[str, float]:
    """Run ``tests`` in the copy; ``("pass" | "fail" | "timeout", seconds)``."""
    env = dict(os.environ, PYTHONPATH=str(copy_root), MPLBACKEND="Agg",
               PYTHONDONTWRITEBYTECODE="1")
    env.pop("CI", None)
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
           "--no-header", "-o", "addopts=", *tests]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, cwd=copy_root, env=env, capture_output=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - t0
    return ("pass" if proc.returncode == 0 else "fail"), time.monotonic() - t0


def run(args: argparse.Namespace) -> dict:
    modules = [m for m in args.module if m in TARGETS] if args.module else list(TARGETS)
    with tempfile.TemporaryDirectory(prefix="pumactl-mutation-") as tmp:
        work = Path(tmp)
        commit = _copy_tree(work, args.rev)
        # The copy must import itself, not the editable install of the work tree.
        check = subprocess.run(
            [sys.executable, "-c", "import pumactl, sys; print(pumactl.__file__)"],
            cwd=work, env=dict(os.environ, PYTHONPATH=str(work)), capture_output=True,
            text=True, check=True).stdout.strip()
        if not check.startswith(str(work)):
            raise SystemExit(f"the copy imports pumactl from {check}, not from {work}")
        report = {"date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                  "commit": commit, "max_per_module": args.max_per_module,
                  "caps": {m: TARGETS[m][2] for m in modules},
                  "seed": args.seed, "modules": {}}
        for module in modules:
            scope, tests, cap = TARGETS[module]
            limit = args.max_per_module if cap is None or args.max_per_module is None \
                else min(cap, args.max_per_module)
            if not (work / module).is_file():
                print(f"{module}: not in this tree, skipped", flush=True)
                continue
            tests = [t for t in tests if (work / t).is_file()]
            allm = collect(module, scope, work)
            chosen = issue_mutants(module, work) + sample(allm, limit, args.seed)
            if args.key:
                chosen = [m for m in issue_mutants(module, work) + allm if m.key in args.key]
                if not chosen:
                    continue
            status, base_s = _pytest(work, tests, timeout=args.max_seconds)
            print(f"{module}: {len(allm)} mutants, running {len(chosen)}; tests "
                  f"{' '.join(tests)} {status} in {base_s:.1f} s", flush=True)
            entry = {"tests": tests, "total_mutants": len(allm), "sampled": len(chosen),
                     "baseline_s": round(base_s, 1), "results": []}
            report["modules"][module] = entry
            if status != "pass":
                entry["error"] = f"unmutated tests {status}"
                continue
            src = (work / module).read_bytes()
            try:
                for i, m in enumerate(chosen, 1):
                    (work / module).write_bytes(apply(src, m))
                    outcome, secs = _pytest(work, tests, timeout=3 * base_s + 20)
                    verdict = {"pass": "survived", "fail": "killed",
                               "timeout": "killed"}[outcome]
                    res = {**asdict(m), "key": m.key, "outcome": outcome, "verdict": verdict,
                           "seconds": round(secs, 1)}
                    for k in ("start", "end", "replacement"):
                        res.pop(k)
                    entry["results"].append(res)
                    print(f"  [{i}/{len(chosen)}] {verdict:10s} {secs:5.1f}s  line {m.line}"
                          f"  {m.qualname}: {m.original} -> {m.mutated}", flush=True)
            finally:
                (work / module).write_bytes(src)
            if args.json:  # after every module, so an interrupted run keeps what it did
                args.json.write_text(json.dumps(report, indent=1) + "\n")
    return report


def _verdict(r: dict) -> str:
    """A result's verdict under the current :data:`EQUIVALENT` list."""
    if r["verdict"] in ("survived", "equivalent"):
        return "equivalent" if r["key"] in EQUIVALENT else "survived"
    return r["verdict"]


def _rate(entry: dict) -> tuple[int, int, int, int, float | None]:
    res = entry.get("results", [])
    killed = sum(_verdict(r) == "killed" for r in res)
    equiv = sum(_verdict(r) == "equivalent" for r in res)
    survived = sum(_verdict(r) == "survived" for r in res)
    denom = killed + survived
    return len(res), killed, equiv, survived, (killed / denom if denom else None)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def markdown(report: dict, before: dict | None) -> str:
    lines = [
        "# Mutation report",
        "",
        f"Measured {report['date']} on commit `{report['commit']}` with "
        f"`nice -n 15 .venv/bin/python scripts/mutation.py"
        + (f" --max-per-module {report['max_per_module']}" if report["max_per_module"] else "")
        + "` (`scripts/mutation.py` says how it works).",
    ]
    lines += [f"\n{n}" for n in report.get("notes", [])]
    for r in report.get("reruns", []):
        lines += ["", f"Re-run after more tests were written (`--key … --update`): {r['mutants']} "
                      f"mutant(s) on commit `{r['commit']}` ({r['date']}); their new results "
                      f"replace the old ones."]
    if before:
        lines += ["", f"*Before*: the same mutants against the tests of commit "
                      f"`{before['commit']}` ({before['date']})."]
        lines += [f"{n}" for n in before.get("notes", [])]
    lines += [
        "",
        "Kill rate = killed / (killed + survived); equivalent mutants (listed with their "
        "reason in `EQUIVALENT` in the script) are left out of it. Mutants are sampled per "
        "module by a stable hash of their key when a module has more than the cap.",
        "",
        "| module | mutants (sampled / all) | killed | equivalent | survived |"
        + (" kill rate before |" if before else "") + " kill rate |",
        "|---|---|---|---|---|" + ("---|" if before else "") + "---|",
    ]
    for module, entry in report["modules"].items():
        n, killed, equiv, survived, rate = _rate(entry)
        row = f"| `{module}` | {n} / {entry['total_mutants']} | {killed} | {equiv} | {survived} |"
        if before:
            b = before["modules"].get(module)
            row += f" {_pct(_rate(b)[4]) if b else '–'} |"
        lines.append(row + f" {_pct(rate)} |")
        if entry.get("error"):
            lines.append(f"| ↳ `{module}`: {entry['error']} | | | | |")
    tot = [_rate(e) for e in report["modules"].values()]
    k = sum(t[1] for t in tot)
    s = sum(t[3] for t in tot)
    row = (f"| **all** | {sum(t[0] for t in tot)} | {k} | {sum(t[2] for t in tot)} | {s} |")
    if before:
        bt = [_rate(e) for e in before["modules"].values()]
        bk, bs = sum(t[1] for t in bt), sum(t[3] for t in bt)
        row += f" {_pct(bk / (bk + bs) if bk + bs else None)} |"
    lines.append(row + f" {_pct(k / (k + s) if k + s else None)} |")
    lines += ["", "## The changes of issue 13", "",
              "Always run (not sampled); each must be killed.", ""]
    bmap = {} if not before else {r["key"]: _verdict(r) for e in before["modules"].values()
                                  for r in e.get("results", [])}
    for e in report["modules"].values():
        for r in e.get("results", []):
            if r["op"] == "issue":
                was = f" (before: {bmap[r['key']]})" if r["key"] in bmap else ""
                lines.append(f"- `{r['module']}` line {r['line']}, "
                             f"{r['qualname'].removeprefix('issue 13: ')}: "
                             f"**{_verdict(r)}**{was}")
    lines += ["", "## Equivalent mutants", ""]
    eq = [r for e in report["modules"].values() for r in e.get("results", [])
          if _verdict(r) == "equivalent"]
    lines += [f"- `{r['key']}` (line {r['line']}): {EQUIVALENT[r['key']]}" for r in eq] \
        or ["none"]
    lines += ["", "## Surviving mutants (tests to write)", ""]
    sv = [r for e in report["modules"].values() for r in e.get("results", [])
          if _verdict(r) == "survived"]
    lines += [f"- `{r['key']}` (line {r['line']})" for r in sv] or ["none"]
    stale = [k for k in EQUIVALENT
             if any(r["key"] == k and _verdict(r) == "killed"
                    for e in report["modules"].values() for r in e.get("results", []))]
    if stale:
        lines += ["", "## Listed as equivalent but killed (remove from EQUIVALENT)", ""]
        lines += [f"- `{k}`" for k in stale]
    if before:
        killed_now = {r["key"] for e in report["modules"].values()
                      for r in e.get("results", []) if _verdict(r) == "killed"}
        newly = [r for e in before["modules"].values() for r in e.get("results", [])
                 if _verdict(r) == "survived" and r["key"] in killed_now]
        lines += ["", f"## Survived before, killed now ({len(newly)})", ""]
        lines += [f"- `{r['key']}` (line {r['line']})" for r in newly] or ["none"]
    return "\n".join(lines) + "\n"


def merge(reports: list[dict]) -> dict:
    """One report from several runs (e.g. modules measured in separate runs)."""
    merged = dict(reports[0])
    merged["modules"] = {}
    for r in reports:
        merged["modules"].update(r["modules"])
    merged["modules"] = {m: merged["modules"][m] for m in TARGETS if m in merged["modules"]}
    merged["date"] = ", ".join(dict.fromkeys(r["date"] for r in reports))
    merged["commit"] = ", ".join(dict.fromkeys(r["commit"] for r in reports))
    return merged


def update(base: dict, new: dict) -> dict:
    """``base`` with the results of ``new`` (a re-run of some mutants) in place."""
    out = json.loads(json.dumps(base))
    n = 0
    for module, entry in new["modules"].items():
        fresh = {r["key"]: r for r in entry.get("results", [])}
        target = out["modules"].setdefault(module, entry)
        if target is entry:
            continue
        target["results"] = [fresh.pop(r["key"], r) for r in target["results"]]
        target["results"] += list(fresh.values())
        target["tests"] = entry["tests"]
        n += len(entry.get("results", []))
    out.setdefault("reruns", []).append({"commit": new["commit"], "date": new["date"],
                                         "mutants": n})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--module", action="append", help="only this module (repeatable)")
    p.add_argument("--max-per-module", type=int, default=25,
                   help="sample at most N mutants per module (0 = all; default 25)")
    p.add_argument("--seed", default="pumactl", help="seed of the stable sample")
    p.add_argument("--rev", help="mutate and test this commit instead of the work tree")
    p.add_argument("--max-seconds", type=float, default=900.0,
                   help="time limit of one unmutated test run [s]")
    p.add_argument("--json", type=Path, help="write the raw results here")
    p.add_argument("--before", type=Path, help="raw results of an earlier run to compare")
    p.add_argument("--out", type=Path, help="write the markdown report here")
    p.add_argument("--from-json", type=Path, action="append",
                   help="only render the report of saved results (repeatable: the modules of "
                        "several runs are merged, later runs win)")
    p.add_argument("--list", action="store_true", help="list the mutants and exit")
    p.add_argument("--key", action="append",
                   help="run only the mutant with this key (repeatable; e.g. survivors)")
    p.add_argument("--update", type=Path,
                   help="merge this run's results into that saved run (same keys replaced)")
    args = p.parse_args(argv)
    if args.max_per_module == 0:
        args.max_per_module = None
    if args.list:
        for module in TARGETS:
            if args.module and module not in args.module:
                continue
            scope, _, cap = TARGETS[module]
            limit = args.max_per_module if cap is None or args.max_per_module is None \
                else min(cap, args.max_per_module)
            allm = collect(module, scope)
            chosen = {m.key for m in sample(allm, limit, args.seed)}
            print(f"{module}: {len(allm)} mutants, {len(chosen)} sampled")
            for m in allm:
                mark = "*" if m.key in chosen else " "
                print(f" {mark} line {m.line:4d}  {m.key}")
        return 0
    report = merge([json.loads(p.read_text()) for p in args.from_json]) if args.from_json \
        else run(args)
    if args.update:
        report = update(json.loads(args.update.read_text()), report)
        args.update.write_text(json.dumps(report, indent=1) + "\n")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    before = json.loads(args.before.read_text()) if args.before else None
    text = markdown(report, before)
    if args.out:
        args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
