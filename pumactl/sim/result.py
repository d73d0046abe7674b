"""The log of one closed-loop run: :class:`SimResult`, its metrics and its files (NPZ, CSV,
a ``pandas.DataFrame``)."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pumactl import params
from pumactl._validate import finite_float, short_repr
from pumactl.hardware import HardwareProfile
from pumactl.io import atomic_path, atomic_write_bytes, read_regular_bytes
from pumactl.kinematics import tool_errors
from pumactl.metrics import compute_metrics, tool_metrics, worst_joint

CSV_CHUNK_ROWS = 10_000
MAX_NPZ_BYTES: int = 512 * 2**20
"""Largest run file :meth:`SimResult.load_npz` reads [bytes]."""
"""Rows formatted at a time by :meth:`SimResult.save_csv`."""


@dataclass
class SimResult:
    """Logs and settings of one run. Arrays have one row per physics step (plus t = 0).

    Attributes:
        time_s: (n,) time [s].
        q, qd: (n, 6) plant joint positions [rad] and velocities [rad/s].
        q_d, qd_d, qdd_d: (n, 6) reference position [rad], velocity [rad/s],
            acceleration [rad/s²].
        tau: (n, 6) commanded joint torque [N·m] applied over [t_k, t_k+1).
        disturbance: (n, 6) disturbance torque on the plant [N·m].
        controller: controller registry name (``pd``, ``pid``, ``flc``, ``fpid`` or a user
            law's ``package.module:ClassName``).
        scenario: the scenario's description (see :meth:`Scenario.describe`).
        params: every gain and scaling the controller used, by its registry names.
        duration_s, hold_s, dt_s, control_every: the run's timing.
        hardware: the hardware profile as plain data (``HardwareProfile.to_dict``).
        tau_cmd: (n, 6) torque the controller commanded [N·m] before delay and saturation,
            or ``None`` on ideal hardware (where it equals ``tau``).
        q_meas, qd_meas: (n, 6) what the controller measured [rad, rad/s] (quantised, noisy
            ``q``; estimated ``qd``), or ``None`` on ideal hardware (where they are ``q``,
            ``qd``).
        signals: the torque law's internal signals (its ``signals()``: a parameter
            estimate, a sliding variable...), each (n, m), sample ``k`` the value after the
            control step at or before ``t_k``; empty for a law that reports none. In the npz
            as ``signal_<name>``, in the CSV as ``sig_<name>`` (m = 1) or
            ``sig_<name>_<i>``.
    """

    time_s: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    q_d: NDArray[np.float64]
    qd_d: NDArray[np.float64]
    qdd_d: NDArray[np.float64]
    tau: NDArray[np.float64]
    disturbance: NDArray[np.float64]
    controller: str
    scenario: dict[str, Any]
    params: dict[str, Any]
    duration_s: float
    hold_s: float
    dt_s: float
    control_every: int = 1
    extra: dict[str, Any] = field(default_factory=dict)
    hardware: dict[str, Any] = field(default_factory=lambda: HardwareProfile().to_dict())
    tau_cmd: NDArray[np.float64] | None = None
    q_meas: NDArray[np.float64] | None = None
    qd_meas: NDArray[np.float64] | None = None
    signals: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    SIGNAL_PREFIX = "signal_"
    ARRAYS = ("time_s", "q", "qd", "q_d", "qd_d", "qdd_d", "tau", "disturbance")
    OPTIONAL_ARRAYS = ("tau_cmd", "q_meas", "qd_meas")

    @property
    def commanded_torque(self) -> NDArray[np.float64]:
        """Torque the controller commanded [N·m] (``tau`` on ideal hardware), (n, 6)."""
        return self.tau if self.tau_cmd is None else self.tau_cmd

    @property
    def e(self) -> NDArray[np.float64]:
        """Position error ``q_d − q`` [rad], (n, 6)."""
        return self.q_d - self.q

    @property
    def de(self) -> NDArray[np.float64]:
        """Velocity error ``qd_d − qd`` [rad/s], (n, 6)."""
        return self.qd_d - self.qd

    @property
    def scenario_name(self) -> str:
        return str(self.scenario.get("name", "?"))

    def meta(self) -> dict[str, Any]:
        """Settings as plain data (JSON-ready)."""
        return {
            "controller": self.controller, "scenario": self.scenario, "params": self.params,
            "duration_s": self.duration_s, "hold_s": self.hold_s, "dt_s": self.dt_s,
            "control_every": self.control_every, "joints": list(params.JOINT_NAMES),
            "hardware": self.hardware, **self.extra,
        }

    def report(self) -> dict[str, Any]:
        """Settings and metrics as ``pumactl simulate --json`` prints them.

        Keys (documented in the README; none may be renamed): ``controller``, ``scenario``,
        ``duration_s``, ``hold_s``, ``dt_s``, ``control_every``, ``params``, ``hardware``,
        ``joints``, ``metrics``, ``overall`` and ``tool`` (the errors at the tool:
        :meth:`tool_metrics` with its ``tool_m``), ``worst_joint`` (the joint with the
        largest ``saturation_fraction`` and ``speed_limit_fraction``, ``None`` where every
        joint's is 0), and ``q0_rad``/``qf_rad`` when they are not
        the paper's, ``reference`` when the run followed a
        :class:`~pumactl.references.Reference`.
        """
        m = self.metrics()
        return {
            "controller": self.controller, "scenario": self.scenario_name,
            "duration_s": self.duration_s, "hold_s": self.hold_s, "dt_s": self.dt_s,
            "control_every": self.control_every, "params": self.params,
            "hardware": self.hardware, **self.extra,
            "joints": m["joints"], "metrics": m["metrics"], "overall": m["overall"],
            "worst_joint": {k: worst_joint(m, k)
                            for k in ("saturation_fraction", "speed_limit_fraction")},
            "tool": {"tool_m": list(self.tool_m), **self.tool_metrics()},
        }

    @property
    def tool_m(self) -> NDArray[np.float64]:
        """The tool point of the run's tool errors, in the flange frame [m] (zeros: the
        flange)."""
        return np.array(self.extra.get("tool_m", (0.0, 0.0, 0.0)), dtype=np.float64)

    def tool_errors(self, tool_m: Any = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per sample, the position error [mm] and orientation error [deg] of the tool at
        ``q`` against the tool at the reference ``q_d`` (:func:`pumactl.kinematics.tool_errors`;
        ``tool_m`` [m] in the flange frame, default :attr:`tool_m`)."""
        return tool_errors(self.q, self.q_d, self.tool_m if tool_m is None else tool_m)

    def tool_metrics(self, tool_m: Any = None) -> dict[str, float]:
        """RMS, largest and final errors at the tool (:func:`pumactl.metrics.tool_metrics`)."""
        return tool_metrics(*self.tool_errors(tool_m))

    def decimate(self, k: int) -> SimResult:
        """A copy with every ``k``-th sample (``t_0, t_k, ...``; the last sample kept), for
        smaller logs. Metrics of the copy are those of the thinned samples.

        Raises:
            ValueError: ``k`` not an integer ≥ 1.
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        if k == 1:
            return self
        n = len(self.time_s)
        idx = np.unique(np.r_[np.arange(0, n, int(k)), n - 1])
        arrays = {name: getattr(self, name)[idx] for name in self.ARRAYS}
        arrays.update({name: getattr(self, name)[idx] for name in self.OPTIONAL_ARRAYS
                       if getattr(self, name) is not None})
        arrays["signals"] = {name: log[idx] for name, log in self.signals.items()}
        return dataclasses.replace(self, **arrays,
                                   extra={**self.extra, "decimated_every": int(k)})

    def to_dataframe(self) -> Any:
        """The log as a ``pandas.DataFrame`` (the columns of :meth:`save_csv`, indexed by
        ``time_s``). Needs pandas: ``pip install 'pumactl[pandas]'``."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("SimResult.to_dataframe needs pandas: pip install "
                              "'pumactl[pandas]' (or pip install pandas)") from None
        return pd.DataFrame(dict(self._columns())).set_index("time_s")

    def _columns(self) -> list[tuple[str, NDArray[np.float64]]]:
        names = params.JOINT_NAMES
        columns: list[tuple[str, NDArray[np.float64]]] = [("time_s", self.time_s)]
        for label, arr in (("q_rad", self.q), ("qd_rad_s", self.qd), ("q_d_rad", self.q_d),
                           ("qd_d_rad_s", self.qd_d), ("e_rad", self.e),
                           ("tau_nm", self.tau), ("tau_dist_nm", self.disturbance)):
            columns += [(f"{label}_{j}", arr[:, i]) for i, j in enumerate(names)]
        for name, log in self.signals.items():
            if log.shape[1] == 1:
                columns.append((f"sig_{name}", log[:, 0]))
            else:
                columns += [(f"sig_{name}_{i}", log[:, i]) for i in range(log.shape[1])]
        return columns

    def metrics(self) -> dict[str, Any]:
        """Per-joint and overall metrics (see :mod:`pumactl.metrics`)."""
        return compute_metrics(self)

    def save_npz(self, path: str | Path) -> Path:
        """Write every array and the settings (as JSON) to a ``.npz`` file."""
        buf = io.BytesIO()
        arrays = {k: getattr(self, k) for k in self.ARRAYS}
        arrays.update({k: getattr(self, k) for k in self.OPTIONAL_ARRAYS
                       if getattr(self, k) is not None})
        arrays.update({f"{self.SIGNAL_PREFIX}{k}": v for k, v in self.signals.items()})
        np.savez_compressed(buf, **arrays, meta=np.array(json.dumps(self.meta())))
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_npz(cls, path: str | Path) -> SimResult:
        """Read a result written by :meth:`save_npz`.

        Raises:
            ValueError: the file is not an npz written by :meth:`save_npz` (not a zip, a
                pickled array, a missing array or key; names the file and the reason), or an
                array has the wrong shape or non-finite values (names the array and the
                file): a replay must never loop on NaN angles.
        """
        # a regular file of bounded size only (a FIFO would block), read before parsing
        data = read_regular_bytes(path, "run file", limit=MAX_NPZ_BYTES)
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in cls.ARRAYS}
                arrays.update({k: z[k] for k in cls.OPTIONAL_ARRAYS if k in z.files})
                signals = {k[len(cls.SIGNAL_PREFIX):]: z[k] for k in z.files
                           if k.startswith(cls.SIGNAL_PREFIX)}
            if not isinstance(meta, dict):
                raise ValueError(f"its meta is a {type(meta).__name__}, not an object")
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            # np.load refuses pickles and non-zips with ValueError/OSError/BadZipFile
            raise ValueError(f"{path} is not a run saved by pumactl simulate --out "
                             f"({type(exc).__name__}: {exc})") from None
        _check_arrays(arrays, str(path))
        _check_meta(meta, str(path))
        extra = {k: v for k, v in meta.items() if k not in {
            "controller", "scenario", "params", "duration_s", "hold_s", "dt_s",
            "control_every", "joints", "hardware"}}
        hw = meta.get("hardware") or HardwareProfile().to_dict()
        return cls(**arrays, controller=meta["controller"], scenario=meta["scenario"],
                   params=meta["params"], duration_s=meta["duration_s"],
                   hold_s=meta["hold_s"], dt_s=meta["dt_s"],
                   control_every=meta["control_every"], extra=extra, hardware=hw,
                   signals=signals)

    def save_csv(self, path: str | Path) -> Path:
        """Write the log as CSV: one row per sample; radians, rad/s, N·m in the headers."""
        columns = self._columns()
        with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow([c for c, _ in columns])
            # In chunks of rows: a cell as a Python string costs ~60 bytes, so formatting
            # the whole log at once needed ~6x its size in memory.
            for lo in range(0, len(self.time_s), CSV_CHUNK_ROWS):
                data = np.column_stack([a[lo:lo + CSV_CHUNK_ROWS] for _, a in columns])
                writer.writerows([[repr(x) for x in row] for row in data.tolist()])
            fh.flush()
            os.fsync(fh.fileno())
        return Path(path)


def _check_meta(meta: dict[str, Any], source: str) -> None:
    """The settings of a saved run: the controller a string, ``dt_s`` > 0, ``duration_s`` > 0,
    ``hold_s`` >= 0 [s] finite, ``control_every`` a positive integer."""
    for key in ("controller", "scenario", "params", "duration_s", "hold_s", "dt_s",
                "control_every"):
        if key not in meta:
            raise ValueError(f"{source} is not a run saved by pumactl simulate --out (its "
                             f"meta has no {key!r})")
    if not isinstance(meta["controller"], str):
        raise ValueError(f"{source}: controller must be a string, got "
                         f"{short_repr(meta['controller'])}")
    if not isinstance(meta["params"], dict):
        raise ValueError(f"{source}: params must be an object, got "
                         f"{short_repr(meta['params'])}")
    try:
        finite_float(f"{source}: dt_s", meta["dt_s"], positive=True)
        finite_float(f"{source}: duration_s", meta["duration_s"], positive=True)
        finite_float(f"{source}: hold_s", meta["hold_s"], nonnegative=True)
    except ValueError as exc:
        raise ValueError(str(exc)) from None
    every = meta["control_every"]
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"{source}: control_every must be a positive integer, got "
                         f"{short_repr(every)}")


def _check_arrays(arrays: dict[str, Any], source: str) -> None:
    """``time_s`` of shape (n,) with n >= 1, every other log array (n, 6), all finite."""
    t = np.asarray(arrays["time_s"])
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"{source}: time_s must have shape (n,) with n >= 1, got shape "
                         f"{t.shape}")
    for name, value in arrays.items():
        a = np.asarray(value)
        if a.dtype.kind not in "fiu":
            raise ValueError(f"{source}: {name} must hold numbers, got dtype {a.dtype}")
        if name != "time_s" and a.shape != (t.size, 6):
            raise ValueError(f"{source}: {name} must have shape ({t.size}, 6) like time_s, "
                             f"got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{source}: {name} holds non-finite values (NaN or infinity)")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise ValueError(f"{source}: time_s must increase strictly, but sample {k + 1} "
                         f"({t[k + 1]!r} s) does not follow sample {k} ({t[k]!r} s)")
