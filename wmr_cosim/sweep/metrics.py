"""The metrics of one run: their names and table columns, the recorded variables each one
needs (checked before a study starts), and :func:`compute_metrics` (run on the worker).

``table1``: ``x_pct``, ``y_pct``, ``phi_pct``, ``avg_pct``, Table 1's percentage deviations
(:func:`wmr_cosim.components.metrics.table1_row`) over ``t >= metrics_from``;
``max_position_error`` [m] (:func:`wmr_cosim.components.metrics.max_position_error`, same
window); ``rms_torque`` [N m]: RMS of both wheels' motor commands over the same window;
``time_saturated`` [s]: the controller's ``time_saturated`` output at the end.

The instances read are the study's roles (``[study] instances``): plant, trajectory and
controller, each an instance name.
"""
from __future__ import annotations

import numpy as np

METRICS = ("table1", "max_position_error", "rms_torque", "time_saturated")
#: metric -> its columns in the table, in order
METRIC_COLUMNS = {"table1": ("x_pct", "y_pct", "phi_pct", "avg_pct"),
                  "max_position_error": ("max_position_error",),
                  "rms_torque": ("rms_torque",), "time_saturated": ("time_saturated",)}
COLUMN_UNITS = {"x_pct": "%", "y_pct": "%", "phi_pct": "%", "avg_pct": "%", "max_position_error": "m",
                "rms_torque": "N.m", "time_saturated": "s"}


#: metric -> {role: the variables it reads}; a metric needs only what it reads.
METRIC_READS = {
    "table1": {"plant": ("x", "y", "phi"), "trajectory": ("x_r", "y_r", "phi_r")},
    "max_position_error": {"plant": ("x", "y"), "trajectory": ("x_r", "y_r")},
    "rms_torque": {"controller": ("tau_r", "tau_l")},
    "time_saturated": {"controller": ("time_saturated",)},
}


def needed_variables(metrics, roles: dict[str, str]) -> dict[str, tuple[str, ...]]:
    """{instance: the variables it must record} for ``metrics``: the union of what each metric
    reads (:data:`METRIC_READS`), and the poses (:func:`compute_metrics` takes them first)."""
    return {inst: tuple(v for v, _ in reads) for inst, reads in metric_reads(metrics, roles).items()}


def metric_reads(metrics, roles: dict[str, str]) -> dict[str, list[tuple[str, str]]]:
    """{instance: [(variable, the first metric that reads it, or "every metric"), ...]}."""
    need: dict[str, list[tuple[str, str]]] = {}
    steps = [("every metric", METRIC_READS["table1"])]   # the poses: compute_metrics reads them first
    steps += [(m, METRIC_READS[m]) for m in METRICS if m in metrics]
    for metric, reads in steps:
        for role, variables in reads.items():
            have = need.setdefault(roles[role], [])
            have.extend((v, metric) for v in variables if v not in {x for x, _ in have})
    return need


def compute_metrics(res, metrics, roles, t_start: float) -> dict[str, float]:
    """The study metrics of one run's results (see the module docstring)."""
    from wmr_cosim.components.metrics import max_position_error, table1_row

    p, tr, c = roles["plant"], roles["trajectory"], roles["controller"]
    t = res["time"]
    out: dict[str, float] = {}
    args = (res[f"{p}.x"], res[f"{p}.y"], res[f"{p}.phi"],
            res[f"{tr}.x_r"], res[f"{tr}.y_r"], res[f"{tr}.phi_r"])
    if "table1" in metrics:
        out.update(table1_row(t, *args, t_start=t_start))
    if "max_position_error" in metrics:
        out["max_position_error"] = max_position_error(t, args[0], args[1], args[3], args[4],
                                                       t_start=t_start)
    if "rms_torque" in metrics:
        w = t >= t_start - 1e-12
        tau_r, tau_l = res[f"{c}.tau_r"][w], res[f"{c}.tau_l"][w]
        out["rms_torque"] = float(np.sqrt(np.mean(0.5 * (tau_r ** 2 + tau_l ** 2))))
    if "time_saturated" in metrics:
        out["time_saturated"] = float(res[f"{c}.time_saturated"][-1])
    return out
