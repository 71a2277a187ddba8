"""In-process closed loop without FMI: trajectory -> controller => plant <- disturbance.

The same fixed-step schedule as the co-simulation master (master/system.py, Timing), so the
two can be compared to rounding error. In macro step k (t_k -> t_k+1):

* ``sampling="sampled"`` (the master's default; the shipped systems connect
  ``controller => plant``): a sampled-data loop. The controller computes u_k from ref(t_k)
  and y(t_k); the plant integrates over [t_k, t_k+1] with u_k and d(t_k). Gauss-Seidel and
  Jacobi give the same result.
* ``sampling="newest"`` (the earlier default), with ``scheme="gauss-seidel"`` (instances
  trajectory, disturbance, controller, plant): the trajectory and the disturbance advance
  first, so the controller reads ref(t_k+1) and y(t_k), and the plant integrates with u_k and
  d(t_k+1): a one-step preview of the reference and the disturbance.
  With ``scheme="jacobi"`` every block reads the outputs of t_k, the plant therefore
  integrates with the controller output of the previous step, u_k-1.

Recorded: one row at t0 after initialisation (controller outputs zero, as FMU start values),
then one row after every macro step with all block outputs at t_k+1 (the controller's: u_k).
"""
from __future__ import annotations

import math

import numpy as np

from .controllers import CONTROL_OUTPUTS, ControlOutput, Controller
from .disturbances import DisturbanceModel, NoDisturbance
from .plant import PLANT_OUTPUTS, WmrParams, WmrPlant
from .trajectories import REFERENCE_OUTPUTS, Trajectory

COLUMNS = ("time",) + REFERENCE_OUTPUTS + PLANT_OUTPUTS + CONTROL_OUTPUTS + ("tau_d_r", "tau_d_l")


def plant_params_on_reference(trajectory: Trajectory, params: WmrParams | None = None, t0: float = 0.0,
                              at_rest: bool = True) -> WmrParams:
    """Plant parameters with the robot placed on the reference posture at t0 (model-notes §6),
    at rest by default, or moving with the reference speeds."""
    params = params or WmrParams()
    ref = trajectory(t0)
    changes = dict(x0=ref.x_r, y0=ref.y_r, phi0=ref.phi_r)
    if not at_rest:
        changes["dtheta_r0"] = (ref.v_r + params.b * ref.omega_r) / params.r
        changes["dtheta_l0"] = (ref.v_r - params.b * ref.omega_r) / params.r
    return params.replace(**changes)


def simulate(trajectory: Trajectory, controller: Controller, plant: WmrPlant,
             disturbance: DisturbanceModel | None = None, *, h: float = 1e-3, stop_time: float = 20.0,
             start_time: float = 0.0, scheme: str = "gauss-seidel", sampling: str = "sampled") -> np.ndarray:
    """Run the loop and return a structured array with the columns of :data:`COLUMNS`."""
    if scheme not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"simulate: scheme must be 'gauss-seidel' or 'jacobi', got {scheme!r}")
    if sampling not in ("sampled", "newest"):
        raise ValueError(f"simulate: sampling must be 'sampled' or 'newest', got {sampling!r}")
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"simulate: step h must be > 0, got {h!r}")
    disturbance = disturbance or NoDisturbance()
    n = int(round((stop_time - start_time) / h))
    out = np.zeros((n + 1, len(COLUMNS)))
    t = start_time
    ref = trajectory(t)
    d = disturbance(t)
    y = plant.outputs()
    u = ControlOutput(*([0.0] * len(CONTROL_OUTPUTS)))
    out[0] = (t, *ref, *y, *u, *d)
    for k in range(n):
        t = start_time + k * h
        t_next = start_time + (k + 1) * h
        if sampling == "sampled":
            u = controller.step(ref, y, h)
            plant.step(t, h, u.tau_r, u.tau_l, d[0], d[1])
            ref = trajectory(t_next)
            d = disturbance(t_next)
        elif scheme == "gauss-seidel":
            ref = trajectory(t_next)
            d = disturbance(t_next)
            u = controller.step(ref, y, h)
            plant.step(t, h, u.tau_r, u.tau_l, d[0], d[1])
        else:
            u_prev = u
            u = controller.step(ref, y, h)
            plant.step(t, h, u_prev.tau_r, u_prev.tau_l, d[0], d[1])
            ref = trajectory(t_next)
            d = disturbance(t_next)
        y = plant.outputs()
        out[k + 1] = (t_next, *ref, *y, *u, *d)
    return np.rec.fromarrays(out.T, names=list(COLUMNS))


def table1_metrics(run: np.ndarray, t_start: float = 5.0) -> dict[str, float]:
    """Table 1 percentage deviations of a recorded run (model-notes §6)."""
    from .metrics import table1_row

    return table1_row(run.time, run.x, run.y, run.phi, run.x_r, run.y_r, run.phi_r, t_start=t_start)
