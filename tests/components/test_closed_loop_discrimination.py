"""Closed-loop tests that tell the controllers apart where they differ (issue 18).

On the paper's circle IAFC and AFC (fixed IN = 0.24 kg m^2) give the same Table 1 numbers to
1e-6 %, with ideal sensors and with a late acceleration reading alike, so a metric test cannot
tell a broken fuzzy IN from a constant one. These tests look where the fuzzy IN leaves 0.24: a
heading error. (a) Which wheel the rule base gives the larger IN; (b) with a late acceleration
reading, what that IN does to the AFC loop against the fixed IN; (c) every controller is
left/right symmetric: the run mirrored about the x-axis is the mirror image of the run.

Runs use the in-process loop (components/closed_loop.py), the default circle and the paper's
disturbance, the robot placed on the reference posture (at rest) with a heading offset.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_cosim.components.closed_loop import plant_params_on_reference, simulate
from wmr_cosim.components.controllers import CONTROLLERS, AfcController, IafcController
from wmr_cosim.components.disturbances import paper_disturbance_params
from wmr_cosim.components.plant import WmrParams, WmrPlant
from wmr_cosim.components.trajectories import TrajectoryParams

H = 1e-3
TRAJ = TrajectoryParams().build()   # counter-clockwise, starts at (1, 0)


def _run(ctrl, *, heading_offset=0.0, delay=0, stop=1.0, mirrored=False):
    """One closed-loop run; ``mirrored``: the whole set-up mirrored about the x-axis (clockwise
    circle, heading offset negated, the paper's right and left disturbances swapped)."""
    traj = TrajectoryParams(rate=-0.5).build() if mirrored else TRAJ
    # Paper: harmonic phase 0 on the right wheel, pi on the left; mirrored, the other way round.
    phases = (math.pi, 0.0) if mirrored else (0.0, math.pi)
    dist = paper_disturbance_params(harmonic_phase_r=phases[0], harmonic_phase_l=phases[1]).build()
    p = plant_params_on_reference(traj, WmrParams(accel_delay_steps=delay))
    p = p.replace(phi0=p.phi0 + (-heading_offset if mirrored else heading_offset))
    return simulate(traj, ctrl, WmrPlant(p), dist, h=H, stop_time=stop)


# -- (a) the direction of the fuzzy IN -----------------------------------------------------------

@pytest.mark.parametrize("heading_offset", [0.3, -0.3])
def test_the_fuzzy_in_is_larger_on_the_right_for_a_positive_heading_error(heading_offset):
    # Paper, section 4.2: "if sin(phi_error) is NB then IN_R is VS and IN_L is VL", ..., PB: IN_R VL,
    # IN_L VS. So e_phi = phi_r - phi > 0 (the robot must turn left, the right wheel speed up)
    # gives IN_R > IN_L, and e_phi < 0 the other way. The offset starts the robot 0.3 rad off.
    r = _run(IafcController(), heading_offset=heading_offset)
    s = np.sin(r.e_phi[1:])
    diff = r.IN_r[1:] - r.IN_l[1:]
    w = np.abs(s) > 0.05          # while the error is clearly one sign
    assert w.sum() > 500 and np.all(np.sign(s[w]) == -np.sign(heading_offset))
    # With evenly spaced sets, ZE -> (M, M) and PS -> (L, S) make IN_R - IN_L rise by 0.12 kg m^2
    # over 0.5 of input: (IN_R - IN_L) / sin(e_phi) is 0.23-0.32 kg m^2 in these runs. 0.15 keeps
    # clear of both that and zero; a right/left swap of the rule outputs makes it -0.23.
    assert np.min(diff[w] / s[w]) > 0.15


# -- (b) IAFC against AFC where IN matters: a late acceleration reading ---------------------------

def _roughness(r, wheel, t_end=1.0):
    """Total variation of the torque's second difference (N m) up to t_end: the AFC loop's
    sample-rate ringing, which the slow tracking motion hardly contributes to."""
    tau = getattr(r, f"tau_{wheel}")[r.time <= t_end]
    return float(np.sum(np.abs(np.diff(tau, 2))))


@pytest.mark.parametrize("heading_offset, raised, lowered", [(-0.5, "r", "l"), (0.5, "l", "r")])
def test_with_a_1_ms_late_reading_the_fuzzy_in_rings_the_wheel_it_raises(heading_offset, raised, lowered):
    # With the reading one sample late the AFC loop of a wheel has its poles at the roots of
    # z^2 - z + IN / J (J ~ 0.33 kg m^2, the eigenvalues of M_bar): |z| = sqrt(IN / J), 0.85 at the
    # fixed 0.24 and 0.95 at the 0.30 the fuzzy IN gives the raised wheel here, so that wheel rings
    # several times longer (observed: 3.3x and 3.6x the fixed IN's roughness) and the lowered one
    # less (0.56x, 0.70x). A constant fuzzy IN gives 1 on both; a right/left swap inverts them.
    # Without the delay the ratios are 1.2 and 0.65-0.89: the latency is what makes IN matter.
    iafc = _run(IafcController(), heading_offset=heading_offset, delay=1)
    afc = _run(AfcController(), heading_offset=heading_offset, delay=1)
    assert getattr(iafc, f"IN_{raised}").max() > 0.28       # the fuzzy IN did leave 0.24
    assert _roughness(iafc, raised) > 2.0 * _roughness(afc, raised)
    assert _roughness(iafc, lowered) < 0.85 * _roughness(afc, lowered)
    # Both still track (the report's 1-sample row): the same position error at 1 s within 1 %.
    e = [math.hypot(r.x[-1] - r.x_r[-1], r.y[-1] - r.y_r[-1]) for r in (iafc, afc)]
    assert e[0] == pytest.approx(e[1], rel=0.01)


def _time_over(r, limit=100.0):
    """First time either torque command exceeds ``limit`` N m (inf if never)."""
    i = np.nonzero((np.abs(r.tau_r) > limit) | (np.abs(r.tau_l) > limit))[0]
    return float(r.time[i[0]]) if len(i) else math.inf


@pytest.mark.parametrize("heading_offset", [0.5, -0.5])
def test_with_a_2_ms_late_reading_iafc_diverges_sooner_than_afc_from_a_heading_error(heading_offset):
    # The report's "2 steps late" row: the fixed 0.24 is above the loop's stability bound
    # (0.618 lambda_min(M_bar) = 0.20 kg m^2 for z^3 - z^2 + IN / J) and IAFC, centred on 0.24,
    # diverges with it; from the reference posture both pass 100 N m at 33 ms.
    # From a heading error the fuzzy IN raises one wheel's IN further above the bound and that
    # mode grows faster: IAFC passes 100 N m at 22 / 12 ms, AFC at 52 / 23 ms (ratios 0.42, 0.52).
    # 0.75 is between those and the ratio 1 of a constant fuzzy IN. (0.1 s: still finite.)
    on_ref = [_time_over(_run(c(), delay=2, stop=0.1)) for c in (IafcController, AfcController)]
    assert max(on_ref) < 0.1 and abs(on_ref[0] - on_ref[1]) <= 2 * H
    t_iafc = _time_over(_run(IafcController(), heading_offset=heading_offset, delay=2, stop=0.1))
    t_afc = _time_over(_run(AfcController(), heading_offset=heading_offset, delay=2, stop=0.1))
    assert t_afc < 0.1 and t_iafc < 0.75 * t_afc


# -- (c) left/right symmetry -----------------------------------------------------------------------

# The mirrored run repeats the run's arithmetic with signs flipped and wheels swapped; what is
# not symmetric bit for bit (the inverse of M_bar, the fuzzy table's interpolation positions)
# leaves 1e-14 (N m, rad, m) after 10 s in these runs. 1e-9 is far above that rounding and far
# below what an asymmetric term gives: a sign slip in one wheel's Coriolis term (plant or
# computed torque) or one wheel's IN on both gives 4e-6 m to 7e-3 m and 6e-3 N m to 3 N m.
TOL_MIRROR = 1e-9


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_mirrored_run_gives_mirrored_states_and_swapped_wheel_torques(name):
    a = _run(CONTROLLERS[name](), heading_offset=0.2, stop=10.0)
    b = _run(CONTROLLERS[name](), heading_offset=0.2, stop=10.0, mirrored=True)
    wrap = np.remainder(a.phi + b.phi + math.pi, 2 * math.pi) - math.pi
    pairs = {
        "x": a.x - b.x, "y": a.y + b.y, "phi": wrap,
        "theta_r": a.theta_r - b.theta_l, "theta_l": a.theta_l - b.theta_r,
        "dtheta_r": a.dtheta_r - b.dtheta_l, "dtheta_l": a.dtheta_l - b.dtheta_r,
        "tau_r": a.tau_r - b.tau_l, "tau_l": a.tau_l - b.tau_r,
        "IN_r": a.IN_r - b.IN_l, "IN_l": a.IN_l - b.IN_r,
        "tau_dstar_r": a.tau_dstar_r - b.tau_dstar_l, "tau_dstar_l": a.tau_dstar_l - b.tau_dstar_r,
    }
    worst = {k: float(np.max(np.abs(v))) for k, v in pairs.items()}
    assert max(worst.values()) < TOL_MIRROR, worst
    # Not trivially symmetric: the run turns and the torques differ between the wheels.
    assert np.max(np.abs(a.tau_r - a.tau_l)) > 1.0 and np.ptp(a.y) > 1.0
