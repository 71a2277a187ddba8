"""Trajectory controllers of the WMR, all behind one interface.

``controller.step(ref, meas, h) -> ControlOutput`` takes the reference (a
:class:`~wmr_cosim.components.trajectories.Reference`) and the measurements (a
:class:`~wmr_cosim.components.plant.PlantOutputs`: pose, velocities, wheel speeds, wheel accelerations
and applied torque, as read at the current sample) and returns the wheel torque commands
with diagnostics. Internal state (AFC memory, filters, the saturation clock) is explicit:
``get_state()`` / ``set_state()`` / ``reset()``.

Controllers (paper, Fig. 2 and section 5; model-notes §4):

* :class:`IafcController`  RAC (eqs. 14-16) -> eq. 12 -> eq. 13 -> AFC (eq. 17) with IN from
  the fuzzy estimator: the paper's proposal.
* :class:`AfcController`   the same with a fixed IN (the "crude approximation"; 0.24 kg m^2).
* :class:`FlController`    Fierro & Lewis (1995): Kanayama's kinematic law backstepped into
  computed torque on the nominal model; no disturbance compensation.
* :class:`RacController`   RAC with computed torque on the nominal model, no compensation.
* :class:`DobController`   RAC with a velocity-form disturbance observer (Ohnishi et al. 1996)
  in place of the AFC loop (beyond the paper).

The discrete AFC loop (model-notes §4). At sample k the sensors give the torque applied
during the previous interval and the wheel acceleration at its end, so

    tau_d*_k = tau_meas_k - IN_k * ddtheta_meas_k        (eq. 17, one sample late)
    tau_k    = IN_k * ddtheta_cmd_k + LPF(tau_d*)_k

For one wheel of inertia J this loop converges for 0 < IN < 2 J. The robot's two wheels are
coupled through M_bar: with ideal sensors the estimate error obeys e_k = (I - M_bar^-1 IN) e_k-1,
so with the same IN on both wheels the loop converges for 0 < IN < 2 lambda_min(M_bar)
(:func:`afc_in_bound`; 2 (M_bar_11 - M_bar_12) = 0.659 kg m^2 with the default inertias, not
2 M_bar_11 = 0.683). Note also the inherent one-step delay of co-simulation between the plant's
outputs and the controller's inputs (style.md): it is this same sample delay.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

from .fuzzy import FuzzyInertia, FuzzyInertiaParams
from .kinematics import body_to_wheel, wheel_acceleration_command, wrap_angle
from .parameters import Params, param, param_like
from .plant import PlantOutputs, WmrParams, coriolis_gain, mass_matrix
from .trajectories import Reference


def afc_in_bound(params: WmrParams | None = None) -> float:
    """The largest IN (the same on both wheels) for which the discrete AFC loop converges
    with ideal sensors: 2 lambda_min(M_bar) [kg m^2] (module docstring)."""
    import numpy as np

    return 2.0 * float(np.linalg.eigvalsh(mass_matrix(params or WmrParams()))[0])


def _nominal(name: str):
    """A controller's nominal-model parameter: same default and unit as the plant's."""
    # Only ever runs while the module is imported (the dataclass bodies below), before mutmut
    # switches a mutant on, so mutation testing cannot judge it (docs/mutation.md).
    return param_like(WmrParams, name, prefix="nominal model: ")  # pragma: no mutate


@dataclass(frozen=True)
class ControllerParams(Params):
    """What every controller knows: the nominal model and the actuator limit."""

    r: float = _nominal("r")
    b: float = _nominal("b")
    d: float = _nominal("d")
    m: float = _nominal("m")
    m_c: float = _nominal("m_c")
    I_c: float = _nominal("I_c")
    I_w: float = _nominal("I_w")
    I_m: float = _nominal("I_m")
    tau_max: float = param(0.0, "N.m", "actuator torque limit per wheel (0 = unlimited)", ge=0.0)

    def nominal_model(self) -> WmrParams:
        return WmrParams(r=self.r, b=self.b, d=self.d, m=self.m, m_c=self.m_c, I_c=self.I_c,
                         I_w=self.I_w, I_m=self.I_m)


@dataclass(frozen=True)
class RacParams(ControllerParams):
    """Resolved acceleration control, eqs. (14)-(16) and (13); paper: all gains 10, alpha = 1."""

    Kpx: float = param(10.0, "1/s2", "RAC proportional gain on x", ge=0.0)
    Kpy: float = param(10.0, "1/s2", "RAC proportional gain on y", ge=0.0)
    Kpphi: float = param(10.0, "1/s2", "RAC proportional gain on the heading (through sin)", ge=0.0)
    Kdx: float = param(10.0, "1/s", "RAC derivative gain on x", ge=0.0)
    Kdy: float = param(10.0, "1/s", "RAC derivative gain on y", ge=0.0)
    Kdphi: float = param(10.0, "1/s", "RAC derivative gain on the heading", ge=0.0)
    alpha: float = param(1.0, "1/m", "virtual correcting radius of eq. (13): adds alpha * lateral acceleration to the yaw acceleration")
    alpha_on_feedforward: bool = param(False, "", "apply alpha to the whole lateral command as printed in eq. (13), reference acceleration included (True), or to its feedback part only (False, default)")


@dataclass(frozen=True)
class AfcParams(RacParams):
    """RAC + AFC with a fixed IN (the paper's AFC benchmark)."""

    IN_fixed: float = param(0.24, "kg.m2", "fixed estimated inertia IN for both wheels (mid band)", gt=0.0)
    afc_filter_tc: float = param(0.0, "s", "time constant of the low-pass filter on tau_d* (0 = off)", ge=0.0)


@dataclass(frozen=True)
class IafcParams(RacParams):
    """RAC + AFC with the fuzzy IN estimator (the paper's IAFC)."""

    afc_filter_tc: float = param(0.0, "s", "time constant of the low-pass filter on tau_d* (0 = off)", ge=0.0)
    IN_min: float = param_like(FuzzyInertiaParams, "IN_min")
    IN_max: float = param_like(FuzzyInertiaParams, "IN_max")
    input_scale: float = param_like(FuzzyInertiaParams, "input_scale")

    def fuzzy(self) -> FuzzyInertiaParams:
        return FuzzyInertiaParams(IN_min=self.IN_min, IN_max=self.IN_max, input_scale=self.input_scale)


@dataclass(frozen=True)
class FlParams(ControllerParams):
    """Fierro & Lewis backstepping. Gains are not in the paper; these defaults track the
    default circle to well below 1 cm without disturbance (see tests/components)."""

    k1: float = param(5.0, "1/s", "Kanayama gain on the along-track error e1", ge=0.0)
    k2: float = param(25.0, "1/m2", "Kanayama gain on the cross-track error e2 (times v_r)", ge=0.0)
    k3: float = param(10.0, "1/m", "Kanayama gain on sin of the heading error (times v_r)", ge=0.0)
    k4: float = param(20.0, "1/s", "velocity-tracking gain of the backstepped torque law", ge=0.0)


@dataclass(frozen=True)
class DobParams(RacParams):
    """RAC + velocity-form disturbance observer on each wheel."""

    dob_cutoff: float = param(100.0, "rad/s", "cutoff of the observer's first-order low-pass filter", gt=0.0)


class ControlOutput(NamedTuple):
    tau_r: float
    tau_l: float
    IN_r: float
    IN_l: float
    tau_dstar_r: float
    tau_dstar_l: float
    e_x: float
    e_y: float
    e_phi: float
    saturated: float
    time_saturated: float


CONTROL_OUTPUTS = ControlOutput._fields
# From one tuple, every step: tuple.__new__ without the named tuple's Python-level _make (or
# __new__ with its 11 arguments).
_make_output = partial(tuple.__new__, ControlOutput)
CONTROL_UNITS = {"tau_r": "N.m", "tau_l": "N.m", "IN_r": "kg.m2", "IN_l": "kg.m2", "tau_dstar_r": "N.m",
                 "tau_dstar_l": "N.m", "e_x": "m", "e_y": "m", "e_phi": "rad", "saturated": "1",
                 "time_saturated": "s"}


# ---------------------------------------------------------------------------------------------
# Building blocks (also the Fig. 2 split blocks)
# ---------------------------------------------------------------------------------------------

def tracking_errors(ref: Reference, meas: PlantOutputs) -> tuple[float, float, float]:
    """Global tracking errors (x_r - x, y_r - y, wrap(phi_r - phi))."""
    return ref.x_r - meas.x, ref.y_r - meas.y, wrap_angle(ref.phi_r - meas.phi)


def rac_wheel_accelerations(p: RacParams, ref: Reference, meas: PlantOutputs) -> tuple[float, float]:
    """RAC (eqs. 14-16) -> inverse motion transform (eq. 12) -> wheel acceleration commands (eq. 13).

    The robot cannot accelerate sideways: its lateral acceleration comes from v * omega. Eq. (13)
    folds the lateral command into the yaw channel through alpha. Printed literally, that also
    folds in the reference's own lateral acceleration (the centripetal v^2 / R on a circle), a
    constant yaw bias that the heading loop has to balance with a standing error (1.8 cm on the
    default circle). By default alpha acts on the feedback part of the lateral command only;
    ``alpha_on_feedforward=True`` gives the printed form.
    """
    ex, ey = ref.x_r - meas.x, ref.y_r - meas.y
    fbx = p.Kdx * (ref.dx_r - meas.dx) + p.Kpx * ex
    fby = p.Kdy * (ref.dy_r - meas.dy) + p.Kpy * ey
    aphi = ref.ddphi_r + p.Kdphi * (ref.dphi_r - meas.dphi) + p.Kpphi * math.sin(ref.phi_r - meas.phi)
    ax, ay = ref.ddx_r + fbx, ref.ddy_r + fby
    # global_to_local (eq. 12 inverted) written out, with one cos/sin for both uses.
    c, s = math.cos(meas.phi), math.sin(meas.phi)
    lx = c * ax + s * ay
    ly = -s * ax + c * ay if p.alpha_on_feedforward else -s * fbx + c * fby
    return wheel_acceleration_command(p.r, p.b, p.alpha, lx, ly, aphi)


class AfcLoop:
    """The AFC inner loop of eq. (17) in discrete form, per wheel, with an optional low-pass
    filter on the estimated disturbance torque."""

    def __init__(self, filter_tc: float = 0.0):
        self.filter_tc = filter_tc
        self.reset()

    def reset(self) -> None:
        self.est = [0.0, 0.0]   # filtered tau_d*

    def get_state(self) -> dict:
        return {"est": list(self.est)}

    def set_state(self, s: dict) -> None:
        self.est = [float(v) for v in s["est"]]

    def step(self, h: float, acc_cmd, IN, tau_meas, acc_meas) -> tuple[tuple[float, float], tuple[float, float]]:
        """Returns (tau commands, estimated disturbance torques tau_d*)."""
        g = 1.0 if self.filter_tc <= 0.0 else -math.expm1(-h / self.filter_tc)
        est = self.est
        dstar = (tau_meas[0] - IN[0] * acc_meas[0], tau_meas[1] - IN[1] * acc_meas[1])
        est[0] += g * (dstar[0] - est[0])
        est[1] += g * (dstar[1] - est[1])
        return (IN[0] * acc_cmd[0] + est[0], IN[1] * acc_cmd[1] + est[1]), (est[0], est[1])


class Saturation:
    """Actuator limit and the clock of time spent saturated."""

    def __init__(self, tau_max: float):
        self.tau_max = tau_max
        self.time = 0.0

    def apply(self, h: float, tr: float, tl: float) -> tuple[float, float, float]:
        lim = self.tau_max
        if lim <= 0.0 or (abs(tr) <= lim and abs(tl) <= lim):
            return tr, tl, 0.0
        self.time += h
        return max(-lim, min(lim, tr)), max(-lim, min(lim, tl)), 1.0


def _check_inputs(ref: Reference, meas: PlantOutputs) -> None:
    # A finite sum means every input is finite (the common case, one C call); otherwise name it.
    if math.isfinite(sum(ref) + sum(meas)):
        return
    for name, v in zip(Reference._fields, ref):
        if v != v or v in (math.inf, -math.inf):
            raise ValueError(f"controller input {name} must be finite, got {v!r}")
    for name, v in zip(PlantOutputs._fields, meas):
        if v != v or v in (math.inf, -math.inf):
            raise ValueError(f"controller input {name} must be finite, got {v!r}")


# ---------------------------------------------------------------------------------------------
# Controllers
# ---------------------------------------------------------------------------------------------

class Controller:
    """Common interface and state handling."""

    params_class: type = ControllerParams

    def __init__(self, params=None):
        self.params = params if params is not None else self.params_class()
        if not isinstance(self.params, self.params_class):
            raise TypeError(f"{type(self).__name__} needs {self.params_class.__name__}, got {type(self.params).__name__}")
        self.sat = Saturation(self.params.tau_max)
        self.reset()

    def reset(self) -> None:
        self.sat.time = 0.0

    def get_state(self) -> dict:
        return {"sat_time": self.sat.time}

    def set_state(self, s: dict) -> None:
        self.sat.time = float(s["sat_time"])

    def step(self, ref: Reference, meas: PlantOutputs, h: float) -> ControlOutput:
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"controller step size h must be > 0 and finite, got {h!r}")
        _check_inputs(ref, meas)
        return self._step(ref, meas, h)

    def step_prechecked(self, ref: Reference, meas: PlantOutputs, h: float) -> ControlOutput:
        """:meth:`step` for a caller that has already checked h (> 0, finite) and every input
        (finite), as the FMU's do_step does: the same outputs, without checking twice."""
        return self._step(ref, meas, h)

    def _finish(self, h, tr, tl, IN, dstar, ref, meas) -> ControlOutput:
        tr, tl, sat = self.sat.apply(h, tr, tl)
        ex, ey, ephi = tracking_errors(ref, meas)
        return _make_output((tr, tl, IN[0], IN[1], dstar[0], dstar[1], ex, ey, ephi, sat, self.sat.time))


class _AfcBase(Controller):
    def __init__(self, params=None):
        super().__init__(params)

    def reset(self) -> None:
        super().reset()
        self.afc = AfcLoop(self.params.afc_filter_tc)

    def get_state(self) -> dict:
        return {**super().get_state(), "afc": self.afc.get_state()}

    def set_state(self, s: dict) -> None:
        super().set_state(s)
        self.afc.set_state(s["afc"])

    def inertia(self, ref, meas) -> tuple[float, float]:
        raise NotImplementedError

    def _step(self, ref, meas, h):
        acc = rac_wheel_accelerations(self.params, ref, meas)
        IN = self.inertia(ref, meas)
        (tr, tl), dstar = self.afc.step(h, acc, IN, (meas.tau_meas_r, meas.tau_meas_l),
                                        (meas.ddtheta_r, meas.ddtheta_l))
        return self._finish(h, tr, tl, IN, dstar, ref, meas)


class AfcController(_AfcBase):
    """RAC + AFC with a fixed IN."""

    params_class = AfcParams

    def inertia(self, ref, meas):
        return self.params.IN_fixed, self.params.IN_fixed


class IafcController(_AfcBase):
    """RAC + AFC with IN from the fuzzy estimator (IAFC)."""

    params_class = IafcParams

    def __init__(self, params=None):
        p = params if params is not None else IafcParams()
        self.fuzzy = FuzzyInertia(p.fuzzy()) if isinstance(p, IafcParams) else None
        super().__init__(p)

    def inertia(self, ref, meas):
        return self.fuzzy.estimate(wrap_angle(ref.phi_r - meas.phi))


class _ComputedTorque:
    """Nominal-model torque tau = M_bar a + V_bar(u) in plain floats."""

    def __init__(self, p: ControllerParams):
        nominal = p.nominal_model()
        self.M = mass_matrix(nominal).ravel().tolist()
        # V_bar = kv dphi [wl, -wr], the plant's own definition on the nominal model
        self.kv = coriolis_gain(nominal)
        self.c = nominal.c

    def torque(self, ar, al, wr, wl):
        M = self.M
        dphi = self.c * (wr - wl)
        k = self.kv * dphi
        return M[0] * ar + M[1] * al + k * wl, M[2] * ar + M[3] * al - k * wr


class RacController(Controller):
    """RAC with computed torque on the nominal model and no disturbance compensation."""

    params_class = RacParams

    def __init__(self, params=None):
        super().__init__(params)
        self.ct = _ComputedTorque(self.params)

    def _step(self, ref, meas, h):
        ar, al = rac_wheel_accelerations(self.params, ref, meas)
        tr, tl = self.ct.torque(ar, al, meas.dtheta_r, meas.dtheta_l)
        return self._finish(h, tr, tl, (0.0, 0.0), (0.0, 0.0), ref, meas)


class DobController(Controller):
    """RAC with a velocity-form disturbance observer per wheel (Ohnishi et al. 1996).

    With J_n the nominal diagonal wheel inertia and g the cutoff, the observer estimates
    tau_dis = g/(s+g) (tau - J_n s w) without differentiating w: xi = LPF(tau + J_n g w),
    tau_dis = xi - J_n g w. It uses the controller's own last command, not a torque sensor, and
    the wheel speed, not an accelerometer: the two compensators differ in what they measure.
    The command is tau = J_n ddtheta_cmd + tau_dis.
    """

    params_class = DobParams

    def __init__(self, params=None):
        super().__init__(params)
        self.Jn = float(mass_matrix(self.params.nominal_model())[0, 0])

    def reset(self) -> None:
        super().reset()
        self.xi = [0.0, 0.0]
        self.last_tau = [0.0, 0.0]
        self.started = False

    def get_state(self) -> dict:
        return {**super().get_state(), "xi": list(self.xi), "last_tau": list(self.last_tau), "started": self.started}

    def set_state(self, s: dict) -> None:
        super().set_state(s)
        self.xi = [float(v) for v in s["xi"]]
        self.last_tau = [float(v) for v in s["last_tau"]]
        self.started = bool(s["started"])

    def _step(self, ref, meas, h):
        g = self.params.dob_cutoff
        Jg = self.Jn * g
        w = (meas.dtheta_r, meas.dtheta_l)
        if not self.started:
            # Start the filter at rest on the current speed: zero initial estimate.
            self.xi = [Jg * w[0], Jg * w[1]]
            self.started = True
        else:
            a = -math.expm1(-g * h)
            for i in (0, 1):
                self.xi[i] += a * (self.last_tau[i] + Jg * w[i] - self.xi[i])
        dis = (self.xi[0] - Jg * w[0], self.xi[1] - Jg * w[1])
        ar, al = rac_wheel_accelerations(self.params, ref, meas)
        out = self._finish(h, self.Jn * ar + dis[0], self.Jn * al + dis[1], (self.Jn, self.Jn), dis, ref, meas)
        self.last_tau = [out.tau_r, out.tau_l]
        return out


def reference_speed_rate(ref) -> float:
    """d v_r / dt, with v_r = dx_r cos phi_r + dy_r sin phi_r the speed of P_o along the heading
    (wmr_cosim.components.trajectories). Not d|v_Pc|/dt: with the constraint heading P_c also
    moves sideways at d omega_r, so the two differ off a circle (by up to 0.005 m/s^2, 1.5 % of
    the peak, on the figure-eight)."""
    c, s = math.cos(ref.phi_r), math.sin(ref.phi_r)
    return ref.ddx_r * c + ref.ddy_r * s + ref.dphi_r * (ref.dy_r * c - ref.dx_r * s)


class FlController(Controller):
    """Fierro & Lewis (1995): Kanayama's kinematic law backstepped into computed torque.

    Errors in the robot frame e = R(phi)^T (p_r - p), e3 = phi_r - phi; the velocity command
    v_c = v_r cos e3 + k1 e1, w_c = w_r + k2 v_r e2 + k3 v_r sin e3 and its time derivative
    (from the measured velocities and the reference accelerations) give the wheel-speed
    command u_c and du_c; tau = M_bar (du_c + k4 (u_c - u)) + V_bar(u) on the nominal model.
    """

    params_class = FlParams

    def __init__(self, params=None):
        super().__init__(params)
        self.ct = _ComputedTorque(self.params)

    def _step(self, ref, meas, h):
        p = self.params
        cp, sp = math.cos(meas.phi), math.sin(meas.phi)
        ex, ey = ref.x_r - meas.x, ref.y_r - meas.y
        dex, dey = ref.dx_r - meas.dx, ref.dy_r - meas.dy
        e1 = cp * ex + sp * ey
        e2 = -sp * ex + cp * ey
        e3 = wrap_angle(ref.phi_r - meas.phi)
        w = meas.dphi
        de1 = w * e2 + cp * dex + sp * dey
        de2 = -w * e1 - sp * dex + cp * dey
        de3 = ref.dphi_r - meas.dphi
        vr, wr_ = ref.v_r, ref.omega_r
        dvr = reference_speed_rate(ref)
        dwr = ref.ddphi_r
        c3, s3 = math.cos(e3), math.sin(e3)
        vc = vr * c3 + p.k1 * e1
        wc = wr_ + p.k2 * vr * e2 + p.k3 * vr * s3
        dvc = dvr * c3 - vr * s3 * de3 + p.k1 * de1
        dwc = dwr + p.k2 * (dvr * e2 + vr * de2) + p.k3 * (dvr * s3 + vr * c3 * de3)
        ucr, ucl = body_to_wheel(p.r, p.b, vc, wc)
        ducr, ducl = body_to_wheel(p.r, p.b, dvc, dwc)
        ar = ducr + p.k4 * (ucr - meas.dtheta_r)
        al = ducl + p.k4 * (ucl - meas.dtheta_l)
        tr, tl = self.ct.torque(ar, al, meas.dtheta_r, meas.dtheta_l)
        return self._finish(h, tr, tl, (0.0, 0.0), (0.0, 0.0), ref, meas)


CONTROLLERS = {
    "IAFC": IafcController,
    "AFC": AfcController,
    "F&L": FlController,
    "RAC": RacController,
    "DOB": DobController,
}


# ---------------------------------------------------------------------------------------------
# The paper's Fig. 2 split into its own blocks (so a user can swap only the IN estimator)
# ---------------------------------------------------------------------------------------------

RAC_BLOCK_OUTPUTS = ("ddtheta_cmd_r", "ddtheta_cmd_l", "e_x", "e_y", "e_phi")
RAC_BLOCK_UNITS = {"ddtheta_cmd_r": "rad/s2", "ddtheta_cmd_l": "rad/s2", "e_x": "m", "e_y": "m", "e_phi": "rad"}


class RacBlock:
    """RAC with the motion transforms (eqs. 12-16, 13): wheel acceleration commands and errors."""

    def __init__(self, params: RacParams | None = None):
        self.params = params or RacParams()

    def step(self, ref: Reference, meas: PlantOutputs) -> tuple[float, ...]:
        _check_inputs(ref, meas)
        ar, al = rac_wheel_accelerations(self.params, ref, meas)
        return (ar, al) + tracking_errors(ref, meas)


@dataclass(frozen=True)
class InertiaEstimatorParams(Params):
    """The IN source of the AFC loop: the fuzzy estimator (IAFC) or a fixed value (AFC)."""

    source: str = param("fuzzy", "", "'fuzzy' (the paper's IAFC) or 'fixed' (IN = IN_fixed)")
    IN_fixed: float = param_like(AfcParams, "IN_fixed")
    IN_min: float = param_like(FuzzyInertiaParams, "IN_min")
    IN_max: float = param_like(FuzzyInertiaParams, "IN_max")
    input_scale: float = param_like(FuzzyInertiaParams, "input_scale")

    def _validate(self) -> None:
        if self.source not in ("fuzzy", "fixed"):
            raise ValueError(f"InertiaEstimatorParams.source: must be 'fuzzy' or 'fixed', got {self.source!r}")
        FuzzyInertiaParams(IN_min=self.IN_min, IN_max=self.IN_max, input_scale=self.input_scale)


class InertiaEstimatorBlock:
    """IN_r, IN_l from the heading error e_phi (rad)."""

    def __init__(self, params: InertiaEstimatorParams | None = None):
        self.params = p = params or InertiaEstimatorParams()
        self.fuzzy = (FuzzyInertia(FuzzyInertiaParams(IN_min=p.IN_min, IN_max=p.IN_max, input_scale=p.input_scale))
                      if p.source == "fuzzy" else None)

    def step(self, e_phi: float) -> tuple[float, float]:
        if not math.isfinite(e_phi):
            raise ValueError(f"input e_phi must be finite, got {e_phi!r}")
        if self.fuzzy is None:
            return self.params.IN_fixed, self.params.IN_fixed
        return self.fuzzy.estimate(e_phi)


@dataclass(frozen=True)
class AfcBlockParams(Params):
    afc_filter_tc: float = param(0.0, "s", "time constant of the low-pass filter on tau_d* (0 = off)", ge=0.0)
    tau_max: float = param(0.0, "N.m", "actuator torque limit per wheel (0 = unlimited)", ge=0.0)


AFC_BLOCK_INPUTS = ("ddtheta_cmd_r", "ddtheta_cmd_l", "IN_r", "IN_l", "tau_meas_r", "tau_meas_l", "ddtheta_r", "ddtheta_l")
AFC_BLOCK_OUTPUTS = ("tau_r", "tau_l", "tau_dstar_r", "tau_dstar_l", "saturated", "time_saturated")


class AfcBlock:
    """The AFC inner loop (eq. 17) with the actuator limit, as a block of its own."""

    def __init__(self, params: AfcBlockParams | None = None):
        self.params = params or AfcBlockParams()
        self.afc = AfcLoop(self.params.afc_filter_tc)
        self.sat = Saturation(self.params.tau_max)

    def reset(self) -> None:
        self.afc.reset()
        self.sat.time = 0.0

    def get_state(self) -> dict:
        return {"afc": self.afc.get_state(), "sat_time": self.sat.time}

    def set_state(self, s: dict) -> None:
        self.afc.set_state(s["afc"])
        self.sat.time = float(s["sat_time"])

    def step(self, h: float, acc_r, acc_l, IN_r, IN_l, tau_meas_r, tau_meas_l, ddtheta_r, ddtheta_l):
        (tr, tl), dstar = self.afc.step(h, (acc_r, acc_l), (IN_r, IN_l), (tau_meas_r, tau_meas_l),
                                        (ddtheta_r, ddtheta_l))
        tr, tl, sat = self.sat.apply(h, tr, tl)
        return tr, tl, dstar[0], dstar[1], sat, self.sat.time
