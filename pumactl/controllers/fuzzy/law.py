"""The paper's fuzzy outer-loop law: scalings around an engine, matched to PD gains.

:class:`FuzzyLaw` computes ``u = S_u · f(e / S_e, ė / S_de)`` per joint with an engine of
:mod:`pumactl.controllers.fuzzy.engine`; :meth:`FuzzyLaw.matching_pd` picks the scalings
whose slopes at the origin equal given PD gains.
"""

from __future__ import annotations

import os
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import vector
from pumactl.controllers.base import BatchedKernel, Kernel, OuterLoopLaw
from pumactl.controllers.fuzzy.engine import (
    DEFAULT_SLOPE_STEP,
    FuzzyEngine,
    check_step,
    make_engine,
    surface_slopes,
)
from pumactl.controllers.fuzzy.fis import FisSystem, load_fis
from pumactl.controllers.fuzzy.rules import N_POINTS, PAPER_RULE_TABLE, RuleTable
from pumactl.controllers.linear import DEFAULT_KP, DEFAULT_KV, stacked_integral_limit

DEFAULT_E_SCALE_RAD: float = 1.0
"""Default error scaling S_e [rad]: the error that maps to the edge (PB) of the universe.

How it was chosen. The scalings are tied together by matching the PD defaults at the origin
(``S_u = Kp·S_e/f_x``, ``S_de = S_u·f_y/Kv``), so S_e alone sets where the fuzzy law departs
from the PD law and where it saturates: ``u_max = S_u·max|f| = Kp·S_e·0.889/f_x``
(f_x = 1.505 for the paper's table, so u_max ≈ 59·S_e rad/s²). The universe must cover the
errors and the corrective accelerations the paper's scenarios demand, or the FLC saturates
and the arm sags under the load: the 6 kg payload needs about 32 rad/s² on joint 5 (the
matched PD settles at e5 = 0.32 rad = 18.5°), the constant disturbance at most ~3.5 rad/s².
S_e = 1 rad gives u_max ≈ 59 rad/s², a margin of about 1.8 on the largest demand, and keeps
the largest PD error of those scenarios at a third of the universe.

Measured (``pumactl simulate --controller flc --scenario payload --e-scale X``, RMS error over
all joints, 5 s move + 1 s hold): S_e = 0.1 rad saturates (70° RMS, joint 5 falls by 270°);
0.25 → 34°; 0.5 → 18°; 1.0 → 9.4°; 2.0 → 10°. Under the constant disturbance the RMS error
is 0.82°, 0.67°, 0.60°, 0.57° and 0.55° for the same values. See the README's FLC section.
"""

# ufuncs bound at module level: one global lookup each on the hot path
_mul = np.multiply
_div = np.divide


# --------------------------------------------------------------------------- the law

class FuzzyLaw(OuterLoopLaw):
    """The paper's fuzzy outer-loop law, ``u = S_u · f(clip(e / S_e), clip(ė / S_de))``.

    Per joint: ``e = q_d − q`` [rad] and ``ė = qd_d − qd`` [rad/s] are normalised by ``S_e``
    and ``S_de``, clipped to [-1, 1], fed to the fuzzy system ``f`` (Mamdani, see
    :mod:`pumactl.controllers.fuzzy`) and the crisp output is scaled by ``S_u`` to ``u``
    [rad/s²]. Near the origin it acts like a PD law with ``Kp = S_u/S_e·f_x`` and
    ``Kv = S_u/S_de·f_y`` (:meth:`small_signal_gains`); :meth:`matching_pd` picks the
    scalings for given gains.

    Args:
        e_scale: ``S_e`` [rad], the error mapped to the universe edge; scalar or 6 values,
            > 0 and finite. Default :data:`DEFAULT_E_SCALE_RAD`.
        de_scale: ``S_de`` [rad/s]; scalar or 6 values, > 0. ``None``: chosen so that
            ``∂u/∂ė`` at the origin is :data:`~pumactl.controllers.linear.DEFAULT_KV`
            (20 s⁻¹) with the ``u_scale`` in use.
        u_scale: ``S_u`` [rad/s²]; scalar or 6 values, > 0. ``None``: chosen so that
            ``∂u/∂e`` at the origin is ``DEFAULT_KP`` (100 s⁻²). With both ``None`` the law
            is ``FuzzyLaw.matching_pd()`` (defaults).
        rule_table: 7×7 output labels; default the paper's Table 1
            (:data:`PAPER_RULE_TABLE`).
        n_points: universe grid size (default :data:`N_POINTS`).
        engine: ``"fast"`` (:class:`FuzzyEngine`, default) or ``"skfuzzy"``
            (:class:`SkfuzzyEngine`, the slow reference).
        fis: a MATLAB Fuzzy Logic Toolbox ``.fis`` file (path or
            :class:`~pumactl.controllers.fuzzy.fis.FisSystem`) whose system ``f`` is, on
            its ranges normalised to [-1, 1], instead of ``rule_table`` (see
            :mod:`pumactl.controllers.fuzzy.fis`; the registry's ``flc`` takes the file's
            range half-widths as the default scalings).

    Raises:
        ValueError: a scale that is not positive and finite or has the wrong length, a bad
            rule table, ``n_points`` or engine name, a ``.fis`` file that does not load (the
            message names its line) or whose rules give no output at zero error.
    """

    name = "flc"

    def __init__(self, e_scale: ArrayLike = DEFAULT_E_SCALE_RAD,
                 de_scale: ArrayLike | None = None, u_scale: ArrayLike | None = None, *,
                 rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS,
                 engine: Literal["fast", "skfuzzy"] | str = "fast", fis: Any = None) -> None:
        self.e_scale = vector("e_scale", e_scale, positive=True)
        de = None if de_scale is None else vector("de_scale", de_scale, positive=True)
        us = None if u_scale is None else vector("u_scale", u_scale, positive=True)
        self.fis = None if fis is None else fis_system(fis)
        """The :class:`~pumactl.controllers.fuzzy.fis.FisSystem` of a ``.fis`` law, else
        ``None``."""
        if self.fis is None:
            self.engine = make_engine(engine, rule_table, n_points)
        else:
            self.engine = self.fis.engine(engine, n_points)
        self.rule_table: RuleTable | None = self.engine.rule_table
        self.n_points: int = self.engine.n_points
        try:
            slopes = surface_slopes(self.engine)
        except RuntimeError as exc:  # a .fis whose rules do not cover zero error
            raise ValueError(f"fis {self.fis.path if self.fis else ''}: the fuzzy system has "
                             f"no output at zero error ({exc}); every (e, de) near 0 needs "
                             f"a rule that fires") from None
        self.surface_slopes: tuple[float, float] = slopes
        """``(f_x, f_y)``: the normalised surface slopes at the origin (measured)."""
        fx, fy = self.surface_slopes
        if us is None:
            us = DEFAULT_KP * self.e_scale / _positive_slope("f_x", fx)
        if de is None:
            de = us * _positive_slope("f_y", fy) / DEFAULT_KV
        self.de_scale: NDArray[np.float64] = de
        self.u_scale: NDArray[np.float64] = us
        self._en = np.zeros(6)
        self._den = np.zeros(6)

    @classmethod
    def matching_pd(cls, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV,
                    e_scale: ArrayLike = DEFAULT_E_SCALE_RAD, *,
                    rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS,
                    engine: Literal["fast", "skfuzzy"] | str = "fast",
                    fis: Any = None) -> FuzzyLaw:
        """A fuzzy law whose small-signal slopes at the origin equal the PD gains.

        With ``u = S_u·f(e/S_e, ė/S_de)``: ``∂u/∂e = S_u/S_e·f_x`` and
        ``∂u/∂ė = S_u/S_de·f_y`` at the origin, so ``S_u = Kp·S_e/f_x`` and
        ``S_de = S_u·f_y/Kv``, with ``f_x, f_y`` measured on the surface
        (:func:`surface_slopes`). Both slopes are positive for the paper's and the diagonal
        table (for the paper's, ``f_x = f_y``, so ``S_de = S_e·Kp/Kv``).

        Args:
            kp: ``∂u/∂e`` to match [s⁻²], scalar or 6 values, > 0.
            kv: ``∂u/∂ė`` to match [s⁻¹], scalar or 6 values, > 0.
            e_scale: ``S_e`` [rad] (kept as given), scalar or 6 values, > 0.
            rule_table: 7×7 output labels.
            n_points: universe grid size.
            engine: ``"fast"`` or ``"skfuzzy"``.
            fis: a ``.fis`` file instead of ``rule_table`` (see :class:`FuzzyLaw`).

        Returns:
            The law; :meth:`small_signal_gains` reports the slopes it achieves. They hold
            for small errors only: with the paper's table the secant gain ``f(x, 0)/x``
            drops from f_x = 1.505 to ≈ 1 for 0.2 ≤ |x| ≤ 2/3 (x = e/S_e), so the law is
            about 2/3 as stiff as the PD beyond ~0.2·S_e, and it saturates at
            ``|u| = (8/9)·S_u`` for |x| ≥ 1.

        Raises:
            ValueError: bad gains or scales (naming the argument), or a rule table whose
                surface slopes at the origin are not positive (then no positive scaling can
                match a positive gain).
        """
        kp_v = vector("kp", kp, positive=True)
        kv_v = vector("kv", kv, positive=True)
        e_v = vector("e_scale", e_scale, positive=True)
        law = cls(e_v, 1.0, 1.0, rule_table=rule_table, n_points=n_points, engine=engine,
                  fis=fis)
        de_v, u_v = _matching_scales(kp_v, kv_v, e_v, law.surface_slopes)
        law.de_scale = de_v
        law.u_scale = u_v
        return law

    def compute(self, e: NDArray[np.float64], de: NDArray[np.float64], dt: float,
                out: NDArray[np.float64]) -> NDArray[np.float64]:
        """Write ``u`` [rad/s²] for error ``e`` [rad] and rate ``de`` [rad/s] into ``out``.

        Stateless (``dt`` is unused); allocates nothing with the fast engine.

        Args:
            e: ``q_d − q`` [rad], shape (6,).
            de: ``qd_d − qd`` [rad/s], shape (6,).
            dt: control period [s] (unused).
            out: float64 array of shape (6,) that receives ``u``.

        Returns:
            ``out``.
        """
        en, den = self._en, self._den
        _div(e, self.e_scale, en)  # positional out: cheaper than out= on 6-wide arrays
        _div(de, self.de_scale, den)
        self.engine.evaluate(en, den, out)
        _mul(out, self.u_scale, out)
        return out

    def small_signal_gains(self, h: float = DEFAULT_SLOPE_STEP,
                           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Measured slopes of this law at zero error: ``(∂u/∂e [s⁻²], ∂u/∂ė [s⁻¹])``.

        Finite differences through :meth:`compute` itself, with steps ``h·S_e`` and
        ``h·S_de`` per joint and the Richardson step of :func:`surface_slopes`, so they show
        what the law actually does (compare with the PD gains ``Kp``, ``Kv``).

        Args:
            h: step in normalised units (see :data:`DEFAULT_SLOPE_STEP`), 0 < h ≤ 0.01.

        Returns:
            Two arrays of shape (6,).

        Raises:
            ValueError: bad ``h``.
        """
        h = check_step(h)
        zero = np.zeros(6)
        up, dn = np.empty(6), np.empty(6)
        slopes = []
        for scale, first in ((self.e_scale, True), (self.de_scale, False)):
            d = []
            for step in (h, 2.0 * h):
                delta = step * scale
                self.compute(delta if first else zero, zero if first else delta, 0.0, up)
                self.compute(-delta if first else zero, zero if first else -delta, 0.0, dn)
                d.append((up - dn) / (2.0 * delta))
            slopes.append(2.0 * d[0] - d[1])
        return slopes[0], slopes[1]

    def params(self) -> dict[str, Any]:  # type: ignore[override]
        """Every scaling used (lists per joint), the rule table, grid size and engine.

        The keys are those of the registry's ``flc`` factory: ``make_law("flc",
        **law.params())`` rebuilds this law. Derived figures are in :meth:`info`.
        """
        out: dict[str, Any] = {
            "e_scale": self.e_scale.tolist(),
            "de_scale": self.de_scale.tolist(),
            "u_scale": self.u_scale.tolist(),
        }
        if self.fis is None:
            out["rule_table"] = [list(row) for row in self.rule_table]
        else:
            out["fis"] = self.fis.path
        out["n_points"] = self.n_points
        out["engine"] = self.engine.name
        return out

    def info(self) -> dict[str, Any]:
        """Derived figures: equivalent PD gains at zero error and the surface slopes."""
        fx, fy = self.surface_slopes
        return {
            "Kp_equivalent_per_s2": (self.u_scale / self.e_scale * fx).tolist(),
            "Kv_equivalent_per_s": (self.u_scale / self.de_scale * fy).tolist(),
            "surface_slopes_fx_fy": [fx, fy],
        }

    def kernel(self, dt: float) -> Kernel:
        """:meth:`compute` on the stacked ``(e, ė)`` buffer: one division by
        ``(S_e, S_de)``, the engine, one multiplication by ``S_u`` (bit-identical)."""
        if not self._own_kernel(FuzzyLaw):
            return super().kernel(dt)
        scales = np.stack([self.e_scale, self.de_scale])
        x = np.empty((2, 6))
        f = np.empty(6)
        u_scale, run = self.u_scale, engine_runner(self.engine, x[0], x[1], f)

        def flc(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
            _div(err, scales, x)
            run()
            _mul(f, u_scale, u)

        return flc

    # batched form (pumactl.sim.lockstep)

    def batch_key(self) -> tuple | None:
        """Fuzzy laws with the same rule table and grid stack (any scalings); ``None`` for
        the scikit-fuzzy engine or a replaced ``compute``."""
        if type(self) is not FuzzyLaw or not self._own_kernel(FuzzyLaw) \
                or self.engine.name != "fast" or self.rule_table is None:
            return None
        return (FuzzyLaw, tuple(map(tuple, self.rule_table)), self.n_points)

    def batched_kernel(self, dt: float, n: int) -> BatchedKernel:
        """The batched kernel of ``n`` copies of this law (see :data:`BatchedKernel`)."""
        return type(self).stacked_kernel([self] * int(n), dt)

    @classmethod
    def stacked_kernel(cls, laws: list, dt: float) -> BatchedKernel:
        """One kernel for ``laws``: the fast engine on all ``6·n`` inputs at once (with
        ``exact_lanes``, so a run's ``u`` does not depend on its batch), the scalings per
        run."""
        return fuzzy_stacked(laws, dt, integral=False)


def fuzzy_stacked(laws: list, dt: float, *, integral: bool) -> BatchedKernel:
    """The batched FLC (``integral=False``) or fuzzy PID kernel of ``laws``."""
    n = len(laws)
    first = laws[0]
    engine = FuzzyEngine(first.rule_table, first.n_points, n_joints=6 * n,
                         exact_lanes=n * 6 >= 2)
    scales = np.ascontiguousarray(np.stack([np.stack([lw.e_scale for lw in laws]),
                                            np.stack([lw.de_scale for lw in laws])]))
    u_scale = np.stack([lw.u_scale for lw in laws])
    x = np.empty((2, n, 6))
    f = np.empty((n, 6))
    run = engine_runner(engine, x[0].reshape(-1), x[1].reshape(-1), f.reshape(-1))
    if not integral:
        def flc(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
            _div(err, scales, x)
            run()
            _mul(f, u_scale, u)

        return flc
    return fpid_kernel(scales, x, run, f, u_scale, np.stack([lw.ki for lw in laws]),
                       np.zeros((n, 6)), stacked_integral_limit(laws), dt)


def fpid_kernel(scales: NDArray[np.float64], x: NDArray[np.float64], run: Any,
                f: NDArray[np.float64], u_scale: NDArray[np.float64], ki: NDArray[np.float64],
                integral: NDArray[np.float64], limit: NDArray[np.float64] | None,
                dt: float) -> Kernel:
    """The fuzzy PID kernel of one run (``(2, 6)`` error, the law's own ``integral``) or of
    stacked runs (``(2, n, 6)``, a fresh ``(n, 6)`` integral): ``∫e += e·dt`` (clamped to
    ``±limit`` unless it is ``None``), ``x = (e, ė)/(S_e, S_de)``, ``run()`` writes
    ``f(x)`` into ``f``, ``u = S_u·f + Ki·∫e`` — the operations of
    ``FuzzyPIDLaw.compute``, in its order."""
    tmp = np.empty_like(integral)
    clamped = limit is not None
    neg_limit = None if limit is None else -limit
    add, clip = np.add, np.clip

    def fpid(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
        _mul(err[0], dt, tmp)
        add(integral, tmp, integral)
        if clamped:
            clip(integral, neg_limit, limit, out=integral)
        _div(err, scales, x)
        run()
        _mul(f, u_scale, u)
        _mul(ki, integral, tmp)
        add(u, tmp, u)

    return fpid


def engine_runner(engine: Any, x_e: NDArray[np.float64], x_de: NDArray[np.float64],
                  out: NDArray[np.float64]) -> Any:
    """``run()`` writing ``engine``'s output for the current ``x_e``, ``x_de`` into ``out``:
    the engine's prebound :meth:`FuzzyEngine.kernel` where it has one, else its
    ``evaluate`` (the scikit-fuzzy engine)."""
    kernel = getattr(engine, "kernel", None)
    if kernel is not None:
        return kernel(x_e, x_de, out)
    evaluate = engine.evaluate

    def run() -> None:
        evaluate(x_e, x_de, out)

    return run


def fis_system(fis: Any) -> Any:
    """``fis`` as a :class:`~pumactl.controllers.fuzzy.fis.FisSystem` (a path is loaded)."""
    if isinstance(fis, FisSystem):
        return fis
    if not isinstance(fis, (str, os.PathLike)):
        raise ValueError(f"fis must be the path of a .fis file or a FisSystem, got "
                         f"{type(fis).__name__}")
    return load_fis(fis)


def _positive_slope(name: str, value: float) -> float:
    if not value > 0.0:
        raise ValueError(
            f"cannot match PD gains: the rule table's surface slope {name} at the origin must "
            f"be > 0 (then no positive scaling can give a positive gain), got {value:.6g}"
        )
    return value


def _matching_scales(kp: ArrayLike, kv: ArrayLike, e_scale: NDArray[np.float64],
                     slopes: tuple[float, float],
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(S_de, S_u)`` with ``S_u/S_e·f_x = Kp`` and ``S_u/S_de·f_y = Kv``."""
    fx = _positive_slope("f_x", slopes[0])
    fy = _positive_slope("f_y", slopes[1])
    u_scale = np.asarray(kp, dtype=np.float64) * e_scale / fx
    de_scale = u_scale * fy / np.asarray(kv, dtype=np.float64)
    return np.broadcast_to(de_scale, (6,)).copy(), np.broadcast_to(u_scale, (6,)).copy()


__all__ = ["DEFAULT_E_SCALE_RAD", "FuzzyLaw"]
