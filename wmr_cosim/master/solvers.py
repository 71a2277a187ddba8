"""The integrators of Model Exchange instances, and their settings in a system file.

A Model Exchange instance is integrated by the master over each of its macro steps, its inputs
held at their values at the step's start (the system's sampling rule). The settings are per
instance, all optional::

    [instances.plant]
    fmu = "VanDerPol.fmu"
    interface = "ModelExchange"      # when the FMU also has a co-simulation interface

    [instances.plant.solver]
    method = "cvode"                 # "cvode" (default: SUNDIALS CVODE, BDF, as bundled by fmpy),
                                     # "euler" or "rk4" (fixed step, explicit)
    relative_tolerance = 1e-5        # cvode: relative tolerance; the absolute one is this times
                                     # each state's nominal value
    max_step = 0.0                   # cvode: the largest internal step [s]; 0 = no limit
    step = 0.0                       # euler, rk4: the fixed step [s]; 0 = the instance's macro step
    event_tolerance = 1e-10          # euler, rk4: a state event is located to this [s] by bisection
                                     # (cvode locates roots itself, to about 1e-13 relative)
    max_event_iterations = 1000      # event iterations at one instant before the run is stopped

:func:`solver_settings` checks the table (one-line errors naming file, instance and key);
:func:`make_integrator` builds the integrator of an instance in continuous-time mode. Each
integrator's ``step(t, t_next)`` integrates from ``t`` towards ``t_next`` and returns
``(state_event, t_reached)``: it stops at the first state event (an event indicator changing
sign, or CVODE's root), else at ``t_next``; ``reset(t)`` restarts it after an event or an input
change (the states may have jumped).
"""
from __future__ import annotations

import math
from ctypes import POINTER, c_double
from dataclasses import dataclass

import numpy as np

from .errors import UserError

METHODS = ("cvode", "euler", "rk4")


@dataclass(frozen=True)
class SolverSettings:
    method: str = "cvode"
    relative_tolerance: float = 1e-5
    max_step: float = 0.0
    step: float = 0.0
    event_tolerance: float = 1e-10
    max_event_iterations: int = 1000

    def describe(self) -> str:
        if self.method == "cvode":
            return f"cvode (relative tolerance {self.relative_tolerance:g})"
        return f"{self.method} (step {self.step:g} s)" if self.step else f"{self.method} (macro step)"


def solver_table(settings: SolverSettings | None) -> dict:
    """The ``[instances.NAME.solver]`` table of ``settings``: its keys that differ from the
    defaults (empty for the defaults or None), so that it reads back as the same settings."""
    if settings is None:
        return {}
    default = SolverSettings()
    return {k: getattr(settings, k) for k in SolverSettings.__dataclass_fields__
            if getattr(settings, k) != getattr(default, k)}


_FLOATS = {"relative_tolerance": (0.0, 1.0), "max_step": (0.0, math.inf), "step": (0.0, math.inf),
           "event_tolerance": (0.0, math.inf)}


def solver_settings(where: str, table) -> SolverSettings:
    """The checked settings of ``[instances.NAME.solver]`` (module docstring); ``where`` starts
    each message ("FILE: instance 'NAME'")."""
    if not isinstance(table, dict):
        raise UserError(f"{where}: solver must be a table [instances.NAME.solver] with method = "
                        f"\"cvode\", \"euler\" or \"rk4\"")
    known = {"method", "max_event_iterations", *_FLOATS}
    for key in table:
        if key not in known:
            raise UserError(f"{where}: solver key '{key}' is unknown; use {', '.join(sorted(known))}")
    method = table.get("method", "cvode")
    if method not in METHODS:
        raise UserError(f"{where}: solver method = {method!r} is unknown; use "
                        f"{', '.join(repr(m) for m in METHODS)}")
    values: dict = {"method": method}
    for key, (low, high) in _FLOATS.items():
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not low <= v < high or (
                    key in ("relative_tolerance", "event_tolerance") and v <= 0):
                raise UserError(f"{where}: solver {key} = {v!r} must be a number in "
                                f"{'(' if key in ('relative_tolerance', 'event_tolerance') else '['}"
                                f"{low:g}, {high:g})")
            values[key] = float(v)
    if "max_event_iterations" in table:
        v = table["max_event_iterations"]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise UserError(f"{where}: solver max_event_iterations = {v!r} must be an integer >= 1")
        values["max_event_iterations"] = v
    return SolverSettings(**values)


class _NoInput:
    """fmpy's CVodeSolver applies its ``input`` at each root evaluation; here the inputs are
    held over the macro step and set by the master, so there is nothing to apply."""

    @staticmethod
    def apply(*args, **kwargs) -> None:
        return None


class ModelCalls:
    """The continuous-time calls of an fmpy Model Exchange object, FMI 2.0 or 3.0, by one name."""

    def __init__(self, model, fmi3: bool, nx: int, nz: int):
        self.nx, self.nz = nx, nz
        self.set_time = model.setTime
        self.get_x = model.getContinuousStates
        self.set_x = model.setContinuousStates
        self.get_dx = model.getContinuousStateDerivatives if fmi3 else model.getDerivatives
        self.get_z = model.getEventIndicators
        self.get_nominals = model.getNominalsOfContinuousStates


class CVode:
    """SUNDIALS CVODE through fmpy's :class:`fmpy.sundials.CVodeSolver`."""

    def __init__(self, calls: ModelCalls, settings: SolverSettings, t0: float):
        from fmpy.sundials import CVodeSolver

        self.solver = CVodeSolver(nx=calls.nx, nz=calls.nz, get_x=calls.get_x, set_x=calls.set_x,
                                  get_dx=calls.get_dx, get_z=calls.get_z,
                                  get_nominals=calls.get_nominals, set_time=calls.set_time,
                                  input=_NoInput(), startTime=t0,
                                  maxStep=settings.max_step or float("inf"),
                                  relativeTolerance=settings.relative_tolerance,
                                  maxNumSteps=100000)

    def step(self, t: float, t_next: float) -> tuple[bool, float]:
        state_event, _, t_reached = self.solver.step(t, t_next)
        return bool(state_event), t_reached

    def reset(self, t: float) -> None:
        self.solver.reset(t)


class FixedStep:
    """Explicit Euler or classical Runge-Kutta 4 with a fixed step, state events located by
    bisection of the step in which an event indicator changes sign (to ``event_tolerance``)."""

    def __init__(self, calls: ModelCalls, settings: SolverSettings, macro_step: float):
        self.calls, self.rk4 = calls, settings.method == "rk4"
        self.h = settings.step or macro_step
        self.tol = settings.event_tolerance
        nx, nz = calls.nx, calls.nz
        self.x, self.x0, self.xs = np.zeros(nx), np.zeros(nx), np.zeros(nx)
        self.k = [np.zeros(nx) for _ in range(4)]
        self.z, self.z0 = np.zeros(nz), np.zeros(nz)
        p = lambda a: a.ctypes.data_as(POINTER(c_double))  # noqa: E731
        self.px, self.pxs, self.pz = p(self.x), p(self.xs), p(self.z)
        self.pk = [p(k) for k in self.k]
        self.reset(0.0)

    def reset(self, t: float) -> None:
        if self.calls.nz:
            self.calls.get_z(self.pz, self.calls.nz)

    def _derivative(self, t: float, x: np.ndarray, i: int) -> np.ndarray:
        calls = self.calls
        self.xs[:] = x
        calls.set_time(t)
        calls.set_x(self.pxs, calls.nx)
        calls.get_dx(self.pk[i], calls.nx)
        return self.k[i]

    def _advance(self, t: float, x0: np.ndarray, dt: float) -> None:
        """self.x = one step of the method from (t, x0) over dt; the FMU left at (t + dt, x)."""
        calls = self.calls
        k1 = self._derivative(t, x0, 0)
        if self.rk4:
            k2 = self._derivative(t + dt / 2, x0 + dt / 2 * k1, 1)
            k3 = self._derivative(t + dt / 2, x0 + dt / 2 * k2, 2)
            k4 = self._derivative(t + dt, x0 + dt * k3, 3)
            self.x[:] = x0 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        else:
            self.x[:] = x0 + dt * k1
        calls.set_time(t + dt)
        calls.set_x(self.px, calls.nx)

    def _crossed(self) -> bool:
        calls = self.calls
        if not calls.nz:
            return False
        calls.get_z(self.pz, calls.nz)
        z0, z = self.z0, self.z
        return bool(np.any(((z0 < 0) & (z >= 0)) | ((z0 > 0) & (z <= 0))))

    def step(self, t: float, t_next: float) -> tuple[bool, float]:
        calls = self.calls
        if calls.nx:
            calls.get_x(self.px, calls.nx)
        while t < t_next:
            dt = min(self.h, t_next - t)
            if t_next - (t + dt) < 1e-12 * max(1.0, abs(t_next)):
                dt = t_next - t
            self.x0[:] = self.x
            self.z0[:] = self.z
            self._advance(t, self.x0, dt)
            if self._crossed():
                return True, self._locate(t, dt)
            t = t_next if dt == t_next - t else t + dt
        return False, t

    def _locate(self, t: float, dt: float) -> float:
        """Bisect [t, t + dt] to the first point past the sign change (within the tolerance);
        the FMU is left there."""
        lo, hi = 0.0, dt
        while hi - lo > self.tol:
            mid = (lo + hi) / 2
            self._advance(t, self.x0, mid)
            if self._crossed():
                hi = mid
            else:
                lo = mid
        self._advance(t, self.x0, hi)
        self._crossed()
        return t + hi


def make_integrator(calls: ModelCalls, settings: SolverSettings, t0: float, macro_step: float):
    if settings.method == "cvode":
        return CVode(calls, settings, t0)
    return FixedStep(calls, settings, macro_step)
