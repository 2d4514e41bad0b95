"""Designs at the edges of the valid range: the answer is a result with a status, never a crash,
and it is the physically right one (review findings)."""

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.batch import evaluate_batch, inputs_from_designs
from vipopt.design import paper_design
from vipopt.errors import DesignError
from vipopt.margins import AttitudeLoop
from vipopt.requirements import evaluate
from vipopt.statespace import FlexibleSystem
from vipopt.structure import build_model, check_struts_constrain


def test_pd_controller_without_integral_action_is_stable():
    # K_i = 0 must not leave integrator states at exactly zero in the closed loop
    d = paper_design()
    d = d.replace(controller=dataclasses.replace(d.controller, integral_gain_n_m_per_rad_s=np.zeros(3)))
    loop = AttitudeLoop(d)
    assert loop.is_stable() and loop.spectral_abscissa() < -1e-3
    assert math.isfinite(loop.margins("z").gain_margin_db)


def test_undamped_decoupled_array_mode_is_marginal_and_not_infinite_transmissibility():
    # with zero array damping the symmetric torsion combination of the three arrays at 4.86 Hz is
    # untouched by the loop: the closed loop is marginal (not asymptotically stable), and the
    # channels that cannot see that mode keep a finite torque deviation
    d = paper_design().with_arrays(damping_ratio=0.0)
    ev = evaluate(d)
    assert ev.closed_loop_stable is False
    assert [r.value for r in ev.requirements if r.name == "closed_loop_spectral_abscissa"] == [0.0]
    assert all(math.isfinite(v.deviation) for v in ev.torque_deviations.values())


def test_undamped_struts_give_an_unstable_loop_and_failing_margins():
    d = paper_design().with_struts(damping_n_s_per_m=0.0)
    ev = evaluate(d)
    assert not ev.closed_loop_stable
    rows = {r.name: r for r in ev.requirements}
    for axis in "xyz":
        assert rows[f"gain_margin_{axis}"].value == -math.inf and not rows[f"gain_margin_{axis}"].passed


def test_low_frequency_lightly_damped_band_extrema():
    # arrays at 1 mHz with 1e-5 damping: peaks and dips 1e-5 wide far below the scaling frequency
    d = paper_design().with_arrays(fundamental_hz=1e-3, damping_ratio=1e-5)
    m = build_model(d)
    from vipopt.analysis import torque_deviations

    dev = torque_deviations(m, 2.0)["rx"]
    # brute force around every pole and zero of the channel
    A, B, C, _ = m.flexible_state_space()
    from vipopt.bandpeak import siso_zeros

    roots = np.concatenate([np.linalg.eigvals(A), siso_zeros(A, B[:, [3]], C[[3], :])])
    roots = roots[(roots.imag > 0) & (roots.imag < 4 * np.pi)]
    fs = FlexibleSystem(m)
    worst_max, worst_min = 0.0, np.inf
    for r in roots:
        z = max(-r.real / abs(r), 1e-12)
        w = r.imag * (1 + np.linspace(-30, 30, 20001) * z)
        g = np.abs(fs.response(w, inputs=[3], outputs=[3])[:, 0, 0])
        worst_max, worst_min = max(worst_max, g.max()), min(worst_min, g.min())
    assert dev.max_transmissibility >= worst_max * (1 - 1e-9)
    assert dev.min_transmissibility <= worst_min * (1 + 1e-9)


@pytest.mark.parametrize("change", ["three_struts", "vertical_struts", "flat"])
def test_mechanisms_are_refused(change):
    d = paper_design()
    s = d.struts
    if change == "three_struts":
        s = dataclasses.replace(s, stiffness_n_per_m=s.stiffness_n_per_m[:3], damping_n_s_per_m=s.damping_n_s_per_m[:3],
                                upper_joints_m=s.upper_joints_m[:3], lower_joints_m=s.lower_joints_m[:3])
    elif change == "vertical_struts":
        s = dataclasses.replace(s, lower_joints_m=s.upper_joints_m.copy())
    else:
        s = dataclasses.replace(s, joint_plane_separation_m=1e-9)
    with pytest.raises(DesignError, match="mechanism"):
        check_struts_constrain(d.replace(struts=s), "x.toml")


def test_batch_matches_single_design_path_on_edge_designs():
    base = paper_design()
    designs = [base, base.with_arrays(damping_ratio=0.0), base.with_struts(damping_n_s_per_m=0.0),
               base.with_arrays(damping_ratio=0.0005), base.with_arrays(fundamental_hz=0.02, damping_ratio=2e-4),
               # arrays just above the torque band: its largest deviation sits just inside the edge
               base.with_struts(2.4e5, 900.0).with_arrays(fundamental_hz=2.0025, damping_ratio=7e-5)]
    br = evaluate_batch(base, inputs_from_designs(base, designs))
    for i, d in enumerate(designs):
        ev = evaluate(d)
        assert br.feasible[i] == ev.feasible
        assert (br.spectral_abscissa[i] < 0) == ev.closed_loop_stable
        assert_allclose(br.torque_deviation[i], [ev.torque_deviations[k].deviation for k in ("rx", "ry", "rz")],
                        rtol=1e-7)
        assert_allclose(br.isolation_peak[i], [ev.isolation_peaks[k].transmissibility
                                               for k in ("x", "y", "z", "rx", "ry", "rz")], rtol=1e-9)
