"""Run N instances of one plant FMU side by side, in libcosim (OSP) or in FMPy.

This module is a reference: it checks the plant FMUs against an independent co-simulation
master, the Open Simulation Platform's libcosim through its Python binding ``libcosimpy``, and
gives a like-for-like FMPy loop to compare results and speed with. Two classes with the same
interface hold the instances:

- :class:`LibcosimSwarm`: one libcosim execution (fixed-step algorithm) with one local slave per
  instance, parameters as libcosim *initial values*, inputs through an *override manipulator*,
  outputs through a *last-value observer* (and a *time-series observer* for the values at
  ``t = 0``, see below).
- :class:`FmpySwarm`: one FMPy ``FMU2Slave`` per instance (FMPy's low-level API), value
  references resolved once, one batched ``getReal``/``setReal`` per instance and call.

and :func:`run_libcosim` / :func:`run_fmpy` drive either one over a fixed number of steps and
return the trajectory, shape ``(n_steps + 1, n_instances, n_outputs)``.

Timing (both runners, so that trajectories compare bit for bit):

- Simulation time is an integer number of nanoseconds, as in libcosim: ``step_s`` is rounded
  to ``step_ns = round(step_s * 1e9)``. Step ``k`` calls ``doStep(t_k, t_(k+1) - t_k)`` with
  ``t_k = float(k * step_ns) / 1e9`` (libcosim's ``to_double_time_point`` and
  ``to_double_duration``), so for a step that is not a binary fraction of a second the
  communication step size may vary by one ulp between steps, identically in both runners.
- Inputs are sample-and-hold: values set before step ``k`` are held over ``[t_k, t_(k+1))``.
  In libcosim an override set through the manipulator is queued and installed at the start of
  the next ``execution.step`` (``step_commencing``), then written with ``fmi2SetReal`` right
  before that step's ``fmi2DoStep``, and it stays in force until overridden again. Inputs are
  therefore *not* seen during initialization; the FMPy runner sets them after
  ``exitInitializationMode`` as well.
- Parameters are set before initialization ends: FMPy sets them in the *instantiated* state;
  libcosim 0.11.2 (checked under gdb) writes each initial value with ``fmi2SetReal`` /
  ``fmi2SetInteger`` in the instantiated state and again in initialization mode, between
  ``fmi2EnterInitializationMode`` and ``fmi2ExitInitializationMode``. The plant FMUs accept
  both and read parameters only in ``fmi2ExitInitializationMode``.

libcosim peculiarities this module works around:

- libcosim initializes the execution lazily, inside the first ``execution.step()``. A last-value
  observer therefore has nothing to show before the first step (it returns zeros, not start
  values) and never shows the values at ``t = 0``. The time-series observer records a sample at
  step 0 right after initialization; :meth:`LibcosimSwarm.recorded` reads it.
- ``libcosimpy`` 0.0.6's ``CosimObserver.time_series_real_samples`` trims its result by counting
  step numbers equal to 0, so a series that starts at step 0 loses its *last* sample. This
  module calls ``cosim_observer_slave_get_real_samples`` (and the integer variant) directly and
  uses the count the C function returns.
- The initialization runs one "iteration" per slave over all slaves (to propagate
  connections), so the first step of an execution costs O(N^2) variable reads: about 2 ms for
  13 slaves, 20 ms for 100, 65 ms for 200 here.
- The local slave is created with ``CosimLocalSlave(fmu_path, instance_name)`` (there is no
  ``create`` class method in 0.0.6); each slave unpacks its own copy of the FMU.

``libcosimpy`` is optional: it is imported only when a :class:`LibcosimSwarm` is created
(``pip install libcosimpy``).
"""

from __future__ import annotations

import ctypes
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

__all__ = [
    "FmuVariable",
    "FmpySwarm",
    "LibcosimSwarm",
    "communication_times",
    "read_variables",
    "run_fmpy",
    "run_libcosim",
    "to_step_ns",
]

#: seconds -> nanoseconds (libcosim's time unit)
NS_PER_S = 1_000_000_000


# ---------------------------------------------------------------- shared helpers


@dataclass(frozen=True)
class FmuVariable:
    """One model variable as the runners need it."""

    name: str
    value_reference: int
    type: str  # "Real" | "Integer" | ...
    causality: str  # "parameter" | "input" | "output" | ...
    start: str | None


def read_variables(fmu_path: str | Path) -> dict[str, FmuVariable]:
    """Variables of an FMU by name, from its ``modelDescription.xml``.

    Parameters
    ----------
    fmu_path : str or Path
        The ``.fmu`` file.

    Returns
    -------
    dict of str to FmuVariable
        In model-description order.
    """
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path))
    return {
        v.name: FmuVariable(v.name, int(v.valueReference), v.type, v.causality, v.start)
        for v in md.modelVariables
    }


def to_step_ns(step_s: float) -> int:
    """Communication step in integer nanoseconds, as libcosim holds it.

    Parameters
    ----------
    step_s : float
        Step size, s; > 0.

    Returns
    -------
    int
        ``round(step_s * 1e9)``, ns; at least 1.
    """
    step_ns = round(float(step_s) * NS_PER_S)
    if not step_s > 0 or step_ns < 1:
        raise ValueError(f"step_s = {step_s!r} s must be > 0 and at least 1 ns")
    return step_ns


def communication_times(n_steps: int, step_ns: int) -> np.ndarray:
    """Communication points ``t_0 .. t_n`` as libcosim passes them to ``fmi2DoStep``.

    Parameters
    ----------
    n_steps : int
        Number of steps ``n``.
    step_ns : int
        Step size, ns.

    Returns
    -------
    numpy.ndarray
        Shape ``(n_steps + 1,)``, s: ``float(k * step_ns) / 1e9`` (exact integer nanoseconds
        converted to double and divided, like ``std::chrono::duration_cast``). Step ``k`` is
        ``doStep(t[k], t[k + 1] - t[k])``.
    """
    return np.array([float(k * step_ns) / NS_PER_S for k in range(n_steps + 1)])


def _lookup(
    variables: Mapping[str, FmuVariable], names: Sequence[str], causality: str | None = None
) -> list[FmuVariable]:
    out = []
    for name in names:
        if name not in variables:
            raise KeyError(f"{name!r} is not a variable of this FMU; it has {sorted(variables)}")
        var = variables[name]
        if causality is not None and var.causality != causality:
            raise ValueError(f"{name!r} is a {var.causality}, not a {causality}")
        out.append(var)
    return out


def _check_params(variables: Mapping[str, FmuVariable], params: Mapping[str, Any]) -> None:
    for var in _lookup(variables, list(params), "parameter"):
        if var.type not in ("Real", "Integer"):
            raise TypeError(f"parameter {var.name!r} has type {var.type}: only Real and Integer")
        value = params[var.name]
        if var.type == "Integer" and int(value) != value:
            raise ValueError(f"parameter {var.name!r} is an Integer, got {value!r}")


def _as_2d(values: Any, n_instances: int, n_names: int) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1 and n_names == 1 and arr.shape[0] == n_instances:
        arr = arr[:, None]
    arr = np.broadcast_to(arr, (n_instances, n_names))
    return arr


class _Swarm:
    """What both runners share: variables by name, value references resolved once, time."""

    variables: dict[str, FmuVariable]
    n_instances: int
    step_ns: int
    steps_done: int

    def _refs(self, names: Sequence[str], causality: str | None = None) -> list[int]:
        """Value references of ``names`` (checked once per distinct tuple, then cached)."""
        key = (tuple(names), causality)
        cache = self.__dict__.setdefault("_ref_cache", {})
        if key not in cache:
            cache[key] = [v.value_reference for v in _lookup(self.variables, names, causality)]
        return cache[key]

    @property
    def time(self) -> float:
        """Current simulation time, s (``steps_done * step_ns / 1e9``)."""
        return float(self.steps_done * self.step_ns) / NS_PER_S

    def get_real(self, names: Sequence[str]) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def get_integer(self, names: Sequence[str]) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def get(self, names: Sequence[str]) -> np.ndarray:
        """Current values of Real and Integer variables, as floats.

        Parameters
        ----------
        names : sequence of str
            Variable names, length ``k``, in any mix of Real and Integer.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_instances, k)``, float, at :attr:`time`.
        """
        key = tuple(names)
        cache = self.__dict__.setdefault("_split_cache", {})
        if key not in cache:
            variables = _lookup(self.variables, names)
            bad = [v.name for v in variables if v.type not in ("Real", "Integer")]
            if bad:
                raise TypeError(f"only Real and Integer variables can be read: {bad}")
            real = [m for m, v in enumerate(variables) if v.type == "Real"]
            integer = [m for m, v in enumerate(variables) if v.type == "Integer"]
            cache[key] = (real, [names[m] for m in real], integer, [names[m] for m in integer])
        real, real_names, integer, integer_names = cache[key]
        out = np.empty((self.n_instances, len(names)))
        if real:
            out[:, real] = self.get_real(real_names)
        if integer:
            out[:, integer] = self.get_integer(integer_names)
        return out


# ---------------------------------------------------------------- libcosim


def _import_libcosimpy():
    try:
        from libcosimpy import CosimLogging
        from libcosimpy._internal import get_last_error_message, libcosimc
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimManipulator import CosimManipulator
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the libcosim reference runner needs libcosimpy (the Open Simulation Platform's "
            "libcosim binding): pip install libcosimpy"
        ) from exc
    return {
        "CosimLogging": CosimLogging,
        "CosimVariableType": CosimVariableType,
        "CosimExecution": CosimExecution,
        "CosimManipulator": CosimManipulator,
        "CosimObserver": CosimObserver,
        "CosimLocalSlave": CosimLocalSlave,
        "libcosimc": libcosimc,
        "last_error": get_last_error_message,
    }


_SAMPLE_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int}


def _samples_function(lib: ctypes.CDLL, kind: str):
    """``cosim_observer_slave_get_<real|integer>_samples`` as an independent ctypes function.

    C signature: ``int64 f(cosim_observer*, int slave, uint32 vr, int64 from_step,
    size_t n_samples, T values[], int64 step_numbers[], int64 times[])``, returning the number
    of samples read (< 0 on error). A private prototype, so that libcosimpy's own wrappers of
    the same symbol (which reset ``argtypes`` on every call) are not disturbed.
    """
    ctype = _SAMPLE_CTYPE[kind]
    proto = ctypes.CFUNCTYPE(
        ctypes.c_int64,
        ctypes.c_void_p,
        ctypes.c_int,
        ctypes.c_uint32,
        ctypes.c_int64,
        ctypes.c_size_t,
        ctypes.POINTER(ctype),
        ctypes.POINTER(ctypes.c_int64),
        ctypes.POINTER(ctypes.c_int64),
    )
    return proto((f"cosim_observer_slave_get_{kind.lower()}_samples", lib))


class LibcosimSwarm(_Swarm):
    """N instances of one FMU in one libcosim execution with a fixed step.

    Parameters
    ----------
    fmu_path : str or Path
        The ``.fmu`` file (FMI 2.0 co-simulation).
    n_instances : int
        Number of instances (local slaves), named ``instance_name.format(i)``.
    step_s : float
        Communication step, s; rounded to whole nanoseconds (:func:`to_step_ns`).
    params_per_instance : sequence of dict, optional
        One ``{parameter name: value}`` per instance (length ``n_instances``), set as libcosim
        initial values (Real or Integer by the model description). Missing names keep the FMU's
        start values.
    record : sequence of str, optional
        Variables (Real or Integer) to record with a time-series observer from step 0 on, for
        :meth:`recorded`. The values at ``t = 0`` are only available this way.
    instance_name : str, optional
        Format string for the slave names, default ``"chute{}"``.
    log_level : str, optional
        libcosim log output level: ``"trace"`` .. ``"fatal"``, default ``"warning"`` (the level is
        process-wide in libcosim).

    Notes
    -----
    Initialization happens inside the first :meth:`step` (libcosim's lazy initialization); until
    then :meth:`get_real` has no values and raises.
    """

    def __init__(
        self,
        fmu_path: str | Path,
        n_instances: int,
        step_s: float,
        params_per_instance: Sequence[Mapping[str, Any]] | None = None,
        *,
        record: Sequence[str] = (),
        instance_name: str = "chute{}",
        log_level: str = "warning",
    ) -> None:
        lc = _import_libcosimpy()
        self._lc = lc
        self.fmu_path = Path(fmu_path)
        if not self.fmu_path.is_file():
            raise FileNotFoundError(self.fmu_path)
        self.variables = read_variables(self.fmu_path)
        self.n_instances = int(n_instances)
        if self.n_instances < 1:
            raise ValueError("n_instances must be >= 1")
        params = list(params_per_instance) if params_per_instance is not None else []
        if params and len(params) != self.n_instances:
            raise ValueError(f"{len(params)} parameter dicts for {self.n_instances} instances")
        for p in params:
            _check_params(self.variables, p)
        self.step_ns = to_step_ns(step_s)
        self.steps_done = 0

        lc["CosimLogging"].log_output_level(
            getattr(lc["CosimLogging"].CosimLogLevel, log_level.upper())
        )
        self._execution = lc["CosimExecution"].from_step_size(step_size=self.step_ns)
        self._slaves = []  # keep the Python wrappers alive as long as the execution
        self._index: list[int] = []
        for i in range(self.n_instances):
            slave = lc["CosimLocalSlave"](
                fmu_path=str(self.fmu_path), instance_name=instance_name.format(i)
            )
            index = self._execution.add_local_slave(local_slave=slave)
            if index < 0:
                self._fail(f"cannot add slave {i} from {self.fmu_path}")
            self._slaves.append(slave)
            self._index.append(index)

        self._manipulator = lc["CosimManipulator"].create_override()
        self._observer = lc["CosimObserver"].create_last_value()
        if not self._execution.add_manipulator(manipulator=self._manipulator):
            self._fail("cannot add the override manipulator")
        if not self._execution.add_observer(observer=self._observer):
            self._fail("cannot add the last-value observer")

        self._recorded = _lookup(self.variables, list(record))
        self._series = None
        if self._recorded:
            self._series = lc["CosimObserver"].create_time_series()
            if not self._execution.add_observer(observer=self._series):
                self._fail("cannot add the time-series observer")
            vtype = lc["CosimVariableType"]
            for index in self._index:
                for var in self._recorded:
                    kind = {"Real": vtype.REAL, "Integer": vtype.INTEGER}.get(var.type)
                    if kind is None:
                        raise TypeError(f"cannot record {var.name!r} of type {var.type}")
                    if not self._series.start_time_series(index, var.value_reference, kind):
                        self._fail(f"cannot record {var.name!r}")

        for index, p in zip(self._index, params, strict=False):
            self._set_initial_values(index, p)

    # -------------------------------------------------------------- internals

    def _fail(self, what: str) -> NoReturn:
        raise RuntimeError(f"libcosim: {what}: {self._lc['last_error']()}")

    def _set_initial_values(self, index: int, params: Mapping[str, Any]) -> None:
        for name, value in params.items():
            var = self.variables[name]
            if var.type == "Integer":
                ok = self._execution.integer_initial_value(index, var.value_reference, int(value))
            else:
                ok = self._execution.real_initial_value(index, var.value_reference, float(value))
            if not ok:
                self._fail(f"cannot set initial value {name} = {value!r} of slave {index}")

    # -------------------------------------------------------------- interface

    def set_inputs(self, names: Sequence[str], values: Any) -> None:
        """Set Real inputs of every instance for the next step (then held: sample-and-hold).

        Parameters
        ----------
        names : sequence of str
            Input variable names (Real, causality input), length ``k``.
        values : array_like
            Shape ``(n_instances, k)`` (or broadcastable to it), in the variables' units.
        """
        refs = self._refs(names, "input")
        arr = _as_2d(values, self.n_instances, len(refs))
        for index, row in zip(self._index, arr, strict=True):
            if not self._manipulator.slave_real_values(index, refs, row.tolist()):
                self._fail(f"cannot override inputs {list(names)} of slave {index}")

    def step(self, n: int = 1) -> None:
        """Advance every instance by ``n`` steps (the first call also initializes).

        Parameters
        ----------
        n : int, optional
            Number of communication steps, default 1.
        """
        if n < 1:
            return
        if not self._execution.step(step_count=n):
            self._fail(f"step failed at t = {self.time} s")
        self.steps_done += n

    def _require_step(self) -> None:
        if self.steps_done == 0:
            raise RuntimeError(
                "libcosim initializes inside the first step: there are no values before it "
                "(use record=... and recorded() for t = 0)"
            )

    def get_real(self, names: Sequence[str]) -> np.ndarray:
        """Current Real values ``(n_instances, len(names))``, float, at :attr:`time` (last-value
        observer)."""
        return self._last(names, self._observer.last_real_values, float)

    def get_integer(self, names: Sequence[str]) -> np.ndarray:
        """Current Integer values ``(n_instances, len(names))``, int64, at :attr:`time`
        (last-value observer)."""
        return self._last(names, self._observer.last_integer_values, np.int64)

    def _last(self, names: Sequence[str], read: Any, dtype: Any) -> np.ndarray:
        self._require_step()
        refs = self._refs(names)
        return np.array([read(i, refs) for i in self._index], dtype)

    def recorded(self, names: Sequence[str], from_step: int = 0, count: int | None = None):
        """Recorded values from the time-series observer, including step 0 (``t = 0``).

        Parameters
        ----------
        names : sequence of str
            Variables given in ``record`` at construction, length ``k``.
        from_step : int, optional
            First step number, default 0 (the values right after initialization).
        count : int, optional
            Number of steps, default all up to :attr:`steps_done`.

        Returns
        -------
        numpy.ndarray
            Shape ``(count, n_instances, k)``, float; row ``j`` is step ``from_step + j``, i.e.
            ``t = (from_step + j) * step_ns / 1e9``.
        """
        self._require_step()
        if self._series is None:
            raise RuntimeError("nothing is recorded: pass record=[...] to the constructor")
        recorded = {v.name: v for v in self._recorded}
        missing = [n for n in names if n not in recorded]
        if missing:
            raise KeyError(f"{missing} not recorded; recorded are {sorted(recorded)}")
        if count is None:
            count = self.steps_done + 1 - from_step
        out = np.empty((count, self.n_instances, len(names)))
        funcs = {kind: _samples_function(self._lc["libcosimc"](), kind) for kind in _SAMPLE_CTYPE}
        observer = ctypes.cast(self._series.ptr(), ctypes.c_void_p)
        steps = (ctypes.c_int64 * count)()
        times = (ctypes.c_int64 * count)()
        for j, index in enumerate(self._index):
            for m, name in enumerate(names):
                var = recorded[name]
                values = (_SAMPLE_CTYPE[var.type] * count)()
                got = funcs[var.type](
                    observer, index, var.value_reference, from_step, count, values, steps, times
                )
                if got != count or list(steps) != list(range(from_step, from_step + count)):
                    self._fail(
                        f"{name} of slave {index}: {got} samples from step {from_step}, "
                        f"wanted {count}"
                    )
                ctype = _SAMPLE_CTYPE[var.type]
                out[:, j, m] = np.frombuffer(values, dtype=np.dtype(ctype)).astype(float)
        return out

    def close(self) -> None:
        """Release the execution and its slaves (also done when the object is collected)."""
        for attr in ("_execution", "_series", "_observer", "_manipulator"):
            setattr(self, attr, None)
        self._slaves = []

    def __enter__(self) -> LibcosimSwarm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- FMPy


class FmpySwarm(_Swarm):
    """N instances of one FMU through FMPy's low-level FMI 2.0 API, stepped one after another.

    Same interface and timing as :class:`LibcosimSwarm` (see the module docstring), except that
    values are available right after initialization (``t = 0``), which happens here in the
    constructor: ``instantiate``, parameters (``setReal``/``setInteger``), ``setupExperiment``
    (start 0, no stop time), ``enterInitializationMode``, ``exitInitializationMode``.

    Parameters
    ----------
    fmu_path : str or Path
        The ``.fmu`` file (FMI 2.0 co-simulation); extracted once to a temporary directory
        shared by all instances.
    n_instances : int
        Number of instances, named ``instance_name.format(i)``.
    step_s : float
        Communication step, s; rounded to whole nanoseconds like libcosim.
    params_per_instance : sequence of dict, optional
        One ``{parameter name: value}`` per instance, set in the *instantiated* state.
    instance_name : str, optional
        Format string for the instance names, default ``"chute{}"``.
    """

    def __init__(
        self,
        fmu_path: str | Path,
        n_instances: int,
        step_s: float,
        params_per_instance: Sequence[Mapping[str, Any]] | None = None,
        *,
        instance_name: str = "chute{}",
    ) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.fmu_path = Path(fmu_path)
        md = read_model_description(str(self.fmu_path))
        self.variables = read_variables(self.fmu_path)
        self.n_instances = int(n_instances)
        if self.n_instances < 1:
            raise ValueError("n_instances must be >= 1")
        params = list(params_per_instance) if params_per_instance is not None else []
        if params and len(params) != self.n_instances:
            raise ValueError(f"{len(params)} parameter dicts for {self.n_instances} instances")
        for p in params:
            _check_params(self.variables, p)
        self.step_ns = to_step_ns(step_s)
        self.steps_done = 0

        self._unzip_dir = extract(str(self.fmu_path))
        self._fmus: list[Any] = []
        try:
            for i in range(self.n_instances):
                fmu = FMU2Slave(
                    guid=md.guid,
                    unzipDirectory=self._unzip_dir,
                    modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=instance_name.format(i),
                )
                fmu.instantiate()
                self._fmus.append(fmu)
                p = params[i] if params else {}
                real = [
                    (self.variables[n].value_reference, float(v))
                    for n, v in p.items()
                    if self.variables[n].type == "Real"
                ]
                integer = [
                    (self.variables[n].value_reference, int(v))
                    for n, v in p.items()
                    if self.variables[n].type == "Integer"
                ]
                if real:
                    fmu.setReal([r for r, _ in real], [v for _, v in real])
                if integer:
                    fmu.setInteger([r for r, _ in integer], [v for _, v in integer])
                fmu.setupExperiment(startTime=0.0)
                fmu.enterInitializationMode()
                fmu.exitInitializationMode()
        except BaseException:
            self.close()
            raise

    def set_inputs(self, names: Sequence[str], values: Any) -> None:
        """Set Real inputs of every instance for the next step (then held: sample-and-hold).

        Parameters
        ----------
        names : sequence of str
            Input variable names (Real, causality input), length ``k``.
        values : array_like
            Shape ``(n_instances, k)`` (or broadcastable to it), in the variables' units.
        """
        refs = self._refs(names, "input")
        arr = _as_2d(values, self.n_instances, len(refs))
        for fmu, row in zip(self._fmus, arr, strict=True):
            fmu.setReal(refs, row.tolist())

    def step(self, n: int = 1) -> None:
        """Advance every instance by ``n`` steps, each ``doStep(t_k, t_(k+1) - t_k)``.

        Parameters
        ----------
        n : int, optional
            Number of communication steps, default 1.
        """
        for _ in range(n):
            t = self.time
            h = float((self.steps_done + 1) * self.step_ns) / NS_PER_S - t
            for fmu in self._fmus:
                fmu.doStep(t, h)
            self.steps_done += 1

    def get_real(self, names: Sequence[str]) -> np.ndarray:
        """Current Real values of every instance.

        Parameters
        ----------
        names : sequence of str
            Real variable names, length ``k``.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_instances, k)``, float, at :attr:`time`.
        """
        refs = self._refs(names)
        return np.array([fmu.getReal(refs) for fmu in self._fmus], float)

    def get_integer(self, names: Sequence[str]) -> np.ndarray:
        """Current Integer values of every instance.

        Parameters
        ----------
        names : sequence of str
            Integer variable names, length ``k``.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_instances, k)``, int64, at :attr:`time`.
        """
        refs = self._refs(names)
        return np.array([fmu.getInteger(refs) for fmu in self._fmus], np.int64)

    def close(self) -> None:
        """Terminate and free every instance and delete the extracted FMU."""
        for fmu in self._fmus:
            try:
                fmu.terminate()
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass
            fmu.freeInstance()
        self._fmus = []
        if getattr(self, "_unzip_dir", None):
            shutil.rmtree(self._unzip_dir, ignore_errors=True)
            self._unzip_dir = None

    def __enter__(self) -> FmpySwarm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- whole runs


def _input_schedule(
    variables: Mapping[str, FmuVariable],
    inputs_per_instance: Sequence[Mapping[str, Any]],
    n_instances: int,
    n_steps: int,
) -> tuple[list[str], np.ndarray]:
    """Input names (union over instances) and values, shape ``(n_steps, n_instances, k)``."""
    if len(inputs_per_instance) != n_instances:
        raise ValueError(f"{len(inputs_per_instance)} input dicts for {n_instances} instances")
    names: list[str] = []
    for inputs in inputs_per_instance:
        names += [n for n in inputs if n not in names]
    for var in _lookup(variables, names, "input"):
        if var.type != "Real":
            raise TypeError(f"input {var.name!r} has type {var.type}: only Real inputs")
    schedule = np.empty((n_steps, n_instances, len(names)))
    for m, name in enumerate(names):
        start = float(variables[name].start or 0.0)
        for j, inputs in enumerate(inputs_per_instance):
            value = np.asarray(inputs.get(name, start), dtype=float)
            if value.ndim == 0:
                schedule[:, j, m] = value
            elif value.shape == (n_steps,):
                schedule[:, j, m] = value
            else:
                raise ValueError(
                    f"input {name!r} of instance {j}: a number or {n_steps} values (one per "
                    f"step), got shape {value.shape}"
                )
    return names, schedule


def _check_run_args(n_steps, params_per_instance, outputs):
    if n_steps < 1:
        raise ValueError("n_steps must be >= 1")
    if not params_per_instance:
        raise ValueError("params_per_instance: one dict per instance (may be empty dicts)")
    if not outputs:
        raise ValueError("outputs: at least one variable name")


def run_libcosim(
    fmu_path: str | Path,
    n_steps: int,
    step_s: float,
    params_per_instance: list[dict],
    inputs_per_instance: list[dict],
    outputs: list[str],
) -> np.ndarray:
    """Run N instances of an FMU in libcosim and return the output trajectory.

    Parameters
    ----------
    fmu_path : str or Path
        The ``.fmu`` file.
    n_steps : int
        Number of communication steps.
    step_s : float
        Communication step, s (rounded to whole ns).
    params_per_instance : list of dict
        One ``{parameter: value}`` per instance; its length is the number of instances ``N``.
    inputs_per_instance : list of dict
        One ``{input: value}`` per instance (length ``N``), Real inputs only. A value is a number
        (held for the whole run) or a sequence of ``n_steps`` numbers, entry ``k`` held over step
        ``k``, ``[t_k, t_(k+1))``. Inputs one instance omits keep their start value there.
    outputs : list of str
        Variables to return (Real or Integer; Integer values are returned as floats), ``M``.

    Returns
    -------
    numpy.ndarray
        Shape ``(n_steps + 1, N, M)``, float; row ``k`` is at ``t_k = k * step`` (row 0: the
        values right after initialization, from libcosim's time-series observer; rows ``1..``:
        the last-value observer after each step).
    """
    _check_run_args(n_steps, params_per_instance, outputs)
    n = len(params_per_instance)
    swarm = LibcosimSwarm(fmu_path, n, step_s, params_per_instance, record=outputs)
    try:
        names, schedule = _input_schedule(swarm.variables, inputs_per_instance, n, n_steps)
        traj = np.empty((n_steps + 1, n, len(outputs)))
        for k in range(n_steps):
            if names:
                swarm.set_inputs(names, schedule[k])
            swarm.step()
            traj[k + 1] = swarm.get(outputs)
        traj[0] = swarm.recorded(outputs, from_step=0, count=1)[0]
        return traj
    finally:
        swarm.close()


def run_fmpy(
    fmu_path: str | Path,
    n_steps: int,
    step_s: float,
    params_per_instance: list[dict],
    inputs_per_instance: list[dict],
    outputs: list[str],
) -> np.ndarray:
    """Run N instances of an FMU with FMPy's low-level API and return the output trajectory.

    Same parameters, timing and result as :func:`run_libcosim`; row 0 is read right after
    ``exitInitializationMode``.

    Returns
    -------
    numpy.ndarray
        Shape ``(n_steps + 1, N, M)``, float; row ``k`` is at ``t_k = k * step``.
    """
    _check_run_args(n_steps, params_per_instance, outputs)
    n = len(params_per_instance)
    swarm = FmpySwarm(fmu_path, n, step_s, params_per_instance)
    try:
        names, schedule = _input_schedule(swarm.variables, inputs_per_instance, n, n_steps)
        traj = np.empty((n_steps + 1, n, len(outputs)))
        traj[0] = swarm.get(outputs)
        for k in range(n_steps):
            if names:
                swarm.set_inputs(names, schedule[k])
            swarm.step()
            traj[k + 1] = swarm.get(outputs)
        return traj
    finally:
        swarm.close()
