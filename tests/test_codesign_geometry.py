"""Hexapod geometry as co-design variables (vipopt.optimize, GEOMETRY_VARIABLES).

The CasADi model's strut basis and rigid modes are symbolic in the geometry; it must equal the
numeric single path (structure.build_model, statespace.frequency_response, margins.AttitudeLoop)
at non-cubic geometries, and its derivatives must match finite differences of that path.
References: Eqs. 9-14 of the seed paper; docs/model.md, "Hexapod parameters" and
"Free-floating realisation" (the M-orthogonal flexible basis).
"""

import dataclasses
import math
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.design import Struts, paper_design
from vipopt.design_io import design_to_toml
from vipopt.errors import DesignError
from vipopt.margins import AttitudeLoop
from vipopt.optimize import GEOMETRY_VARIABLES, CoDesignProblem, DesignVariable, SymbolicModel
from vipopt.requirements import evaluate
from vipopt.statespace import frequency_response
from vipopt.studies.spec import load_study
from vipopt.structure import build_model

FREQ_HZ = [0.05, 0.9, 1.23, 7.1, 12.5, 100.0, 400.0]
NAMES = ("upper_joint_radius_m", "lower_joint_radius_m", "upper_joint_half_spacing_deg",
         "lower_joint_half_spacing_deg", "joint_plane_separation_m")
#: A non-cubic 6-6 platform: unequal radii and pair spacings, h off the cubic 0.3536 m.
GEOMETRY = dict(zip(NAMES, (0.42, 0.61, 7.0, 13.0, 0.41)))


def _parametric(design=None):
    d = paper_design() if design is None else design
    return d.replace(struts=Struts(upper_joint_radius_m=0.5, lower_joint_radius_m=0.5,
                                   stiffness_n_per_m=d.struts.stiffness_n_per_m,
                                   damping_n_s_per_m=d.struts.damping_n_s_per_m))


def _with_geometry(design, values):
    return design.replace(struts=dataclasses.replace(design.struts, **values))


def _symbolic(design, names, loop_model="coupled"):
    """The symbolic model with the strut parameters and the named geometry as symbols."""
    k, c = ca.MX.sym("k", 6), ca.MX.sym("c", 6)
    geo = {n: ca.MX.sym(n) for n in names}
    sym = SymbolicModel(design, k, c, float(design.arrays[0].frequencies_hz[0]),
                        float(design.arrays[0].damping_ratio[0]), geometry=geo)
    sym.loop_model = loop_model
    return sym, [k, c] + [geo[n] for n in names]


@pytest.mark.parametrize("loop_model", ["coupled", "cascade"])
def test_symbolic_geometry_equals_the_numeric_path(loop_model):
    base = _parametric()
    sym, inputs = _symbolic(base, NAMES, loop_model)
    d = _with_geometry(base, GEOMETRY).with_struts(np.linspace(1e5, 2e5, 6), np.linspace(500.0, 900.0, 6))
    d = d.replace(controller=dataclasses.replace(d.controller, loop_model=loop_model))
    args = [d.struts.stiffness_n_per_m, d.struts.damping_n_s_per_m] + [GEOMETRY[n] for n in NAMES]
    model = build_model(d)
    K, K_e = ca.Function("K", inputs, [sym.K, sym.K_e])(*args)
    assert_allclose(np.array(K), model.K, rtol=0, atol=1e-12 * np.abs(model.K).max())
    assert_allclose(np.array(K_e), model.K_e, rtol=0, atol=1e-12 * np.abs(model.K_e).max())
    loop = AttitudeLoop(d, model)
    for f, G_num in zip(FREQ_HZ, frequency_response(model, FREQ_HZ)):
        w = 2 * np.pi * f
        Gr, Gi = ca.Function("G", inputs, list(sym.transmissibility(w)))(*args)
        assert_allclose(np.array(Gr) + 1j * np.array(Gi), G_num, rtol=0, atol=1e-9 * np.abs(G_num).max())
        P = ca.Function("P", inputs, list(sym.loop_plant(w)))(*args)
        for axis in "xyz":
            Lr, Li = ca.Function("L", inputs, list(sym.loop(w, axis)))(*args)
            L_num = loop.loop_response([w], axis)[0]
            assert abs(float(Lr) + 1j * float(Li) - L_num) <= 1e-9 * abs(L_num)
        assert np.all(np.isfinite(np.array(P[0])))


def test_symbolic_separation_on_explicit_joint_lists_equals_the_numeric_path():
    # h alone needs no hexapod parameters: the paper's joint lists with h = 0.30 m
    base = paper_design()
    sym, inputs = _symbolic(base, ["joint_plane_separation_m"])
    d = base.replace(struts=dataclasses.replace(base.struts, joint_plane_separation_m=0.30))
    args = [d.struts.stiffness_n_per_m, d.struts.damping_n_s_per_m, 0.30]
    model, loop = build_model(d), AttitudeLoop(d)
    for f, G_num in zip(FREQ_HZ, frequency_response(model, FREQ_HZ)):
        w = 2 * np.pi * f
        Gr, Gi = ca.Function("G", inputs, list(sym.transmissibility(w)))(*args)
        assert_allclose(np.array(Gr) + 1j * np.array(Gi), G_num, rtol=0, atol=1e-9 * np.abs(G_num).max())
        Lr, Li = ca.Function("L", inputs, list(sym.loop(w, "y")))(*args)
        L_num = loop.loop_response([w], "y")[0]
        assert abs(float(Lr) + 1j * float(Li) - L_num) <= 1e-9 * abs(L_num)


def _numeric_requirements(design):
    """|G_rz|^2 at 150 Hz (isolation), |G_rx|^2 at 1.5 Hz (torque band), Re L_y at 7 Hz (gain
    margin): one smooth requirement expression of each group, on the numeric path."""
    G = frequency_response(build_model(design), [150.0, 1.5])
    L = AttitudeLoop(design).loop_response([2 * np.pi * 7.0], "y")[0]
    return np.array([abs(G[0, 5, 5]) ** 2, abs(G[1, 3, 3]) ** 2, L.real])


def test_geometry_gradients_match_central_differences_of_the_numeric_path():
    base = _with_geometry(_parametric(), GEOMETRY)
    sym, inputs = _symbolic(base, NAMES)
    Gh_r, Gh_i = sym.transmissibility(2 * np.pi * 150.0)
    Gt_r, Gt_i = sym.transmissibility(2 * np.pi * 1.5)
    Lr, _ = sym.loop(2 * np.pi * 7.0, "y")
    expr = ca.vertcat(Gh_r[5, 5] ** 2 + Gh_i[5, 5] ** 2, Gt_r[3, 3] ** 2 + Gt_i[3, 3] ** 2, Lr)
    geo_syms = inputs[2:]
    jac = ca.Function("J", inputs, [expr, ca.jacobian(expr, ca.vertcat(*geo_syms))])
    args = [base.struts.stiffness_n_per_m, base.struts.damping_n_s_per_m] + [GEOMETRY[n] for n in NAMES]
    value, J = (np.array(a) for a in jac(*args))
    assert_allclose(value.ravel(), _numeric_requirements(base), rtol=1e-9)
    for j, name in enumerate(NAMES):
        step = 1e-5 * GEOMETRY[name]
        up = _numeric_requirements(_with_geometry(base, {name: GEOMETRY[name] + step}))
        down = _numeric_requirements(_with_geometry(base, {name: GEOMETRY[name] - step}))
        fd = (up - down) / (2 * step)
        # central differences are exact to O(step^2) ~ 1e-10 relative; rounding in the
        # numeric path (about 1e-13 |g| / step) sets the floor
        assert_allclose(J[:, j], fd, rtol=1e-6, atol=1e-7 * np.abs(value).max() / GEOMETRY[name], err_msg=name)


def test_geometry_variable_on_explicit_joint_lists_is_refused():
    with pytest.raises(DesignError) as info:
        CoDesignProblem(paper_design(), [DesignVariable("strut_stiffness_n_per_m", 2e4, 1e6),
                                         DesignVariable("struts.upper_joint_radius_m", 0.3, 0.7, "linear")])
    text = str(info.value)
    assert "\n" not in text and text.startswith("struts.upper_joint_radius_m: ")
    assert "explicit joint lists" in text and "hexapod parameters" in text


@pytest.mark.parametrize("name,lower,upper,fragment", [
    ("struts.lower_joint_radius_m", 0.0, 0.7, "positive"),
    ("struts.joint_plane_separation_m", -0.1, 0.5, "positive"),
    ("struts.upper_joint_half_spacing_deg", 0.0, 70.0, "within [0, 60]"),
])
def test_geometry_bounds_out_of_range_are_refused(name, lower, upper, fragment):
    with pytest.raises(DesignError, match=re.escape(fragment)):
        CoDesignProblem(_parametric(), [DesignVariable(name, lower, upper, "linear")])


def test_study_with_a_geometry_variable_on_joint_lists_is_refused_in_one_line(tmp_path):
    (tmp_path / "design.toml").write_text(design_to_toml(paper_design()))
    study = tmp_path / "geo.toml"
    study.write_text('[study]\nkind = "optimize"\ndesign = "design.toml"\n\n[optimize]\nstarts = 1\n\n'
                     '[optimize.variables."struts.lower_joint_radius_m"]\nlower = 0.4\nupper = 0.6\n'
                     'scale = "linear"\n')
    with pytest.raises(DesignError) as info:
        load_study(study)
    text = str(info.value)   # the CLI prints this line and exits 2
    assert "\n" not in text and text.startswith(f"{study}: [optimize.variables.struts.lower_joint_radius_m]: ")
    assert "explicit joint lists" in text


def test_the_geometry_variables_are_the_sweep_keys():
    from vipopt.parameters import parameter_names

    assert set(GEOMETRY_VARIABLES) <= set(parameter_names())


@pytest.mark.slow   # about 9 s, the solver's build
def test_a_mechanism_point_is_an_infeasible_result_not_a_crash():
    # alpha_u + alpha_l = 60 deg with equal radii: all six struts vertical (docs/model.md)
    variables = [DesignVariable("struts.upper_joint_half_spacing_deg", 0.0, 60.0, "linear"),
                 DesignVariable("struts.lower_joint_half_spacing_deg", 0.0, 60.0, "linear")]
    rigid_arrays = _parametric().without_array_flexibility()   # a small model: a quick build
    problem = CoDesignProblem(rigid_arrays, variables, ipopt_options={"ipopt.max_iter": 0})
    with pytest.raises(DesignError, match="mechanism"):
        problem.design_at(np.array([0.5, 0.5]))
    result = problem.solve(np.array([0.5, 0.5]))
    assert not result.feasible and result.design is None and result.requirements == []
    assert "mechanism" in result.message and math.isnan(result.objective)
    assert result.values == {"struts.upper_joint_half_spacing_deg": 30.0, "struts.lower_joint_half_spacing_deg": 30.0}
    result.frame()   # the table row of a refused point


@pytest.mark.slow
def test_codesign_with_the_geometry_free_beats_the_cubic_start():
    # start: the cubic co-design's optimum (results/codesign/, isolation peak 0.0498); the
    # separation and the upper radius join the strut stiffness and damping
    cubic = _parametric().with_struts(121268.0, 747.758).with_arrays(damping_ratio=0.0155493)
    variables = [DesignVariable("strut_stiffness_n_per_m", 2e4, 1e6), DesignVariable("strut_damping_n_s_per_m", 50, 5000),
                 DesignVariable("struts.joint_plane_separation_m", 0.3, 0.45, "linear")]
    problem = CoDesignProblem(cubic, variables, spare_slots=4,
                              ipopt_options={"ipopt.hessian_approximation": "limited-memory"})
    result = problem.solve()
    assert result.success and result.feasible, result.message
    # the verified verdict is on the optimum's geometry
    assert result.design.struts.joint_plane_separation_m == pytest.approx(
        result.values["struts.joint_plane_separation_m"], rel=1e-12)
    ev = evaluate(result.design)
    assert ev.feasible and ev.group_worst("isolation") == pytest.approx(result.objective, rel=1e-12)
    assert result.objective <= evaluate(cubic).group_worst("isolation")


def test_symbolic_geometry_with_a_bus_inertia_change_equals_the_numeric_path():
    # an uncertainty scenario's model: the bus inertia changes as well as h and the radii (both
    # enter the M-orthogonal projection of the flexible basis)
    base = _parametric()
    names = ("upper_joint_radius_m", "lower_joint_radius_m", "joint_plane_separation_m")
    k, c = ca.MX.sym("k", 6), ca.MX.sym("c", 6)
    geo = {n: ca.MX.sym(n) for n in names}
    delta = ca.MX.sym("delta", 3, 3)
    sym = SymbolicModel(base, k, c, float(base.arrays[0].frequencies_hz[0]), float(base.arrays[0].damping_ratio[0]),
                        bus_inertia_delta=delta, geometry=geo)
    d_inertia = np.array([[80.0, 5.0, 0.0], [5.0, -60.0, 2.0], [0.0, 2.0, 40.0]])
    d = _with_geometry(base, {n: GEOMETRY[n] for n in names})
    d = d.replace(bus=dataclasses.replace(d.bus, inertia_kg_m2=d.bus.inertia_kg_m2 + d_inertia))
    inputs = [k, c, delta] + [geo[n] for n in names]
    args = [d.struts.stiffness_n_per_m, d.struts.damping_n_s_per_m, d_inertia] + [GEOMETRY[n] for n in names]
    model, loop = build_model(d), AttitudeLoop(d)
    for f, G_num in zip(FREQ_HZ, frequency_response(model, FREQ_HZ)):
        w = 2 * np.pi * f
        Gr, Gi = ca.Function("G", inputs, list(sym.transmissibility(w)))(*args)
        assert_allclose(np.array(Gr) + 1j * np.array(Gi), G_num, rtol=0, atol=1e-9 * np.abs(G_num).max())
        for axis in "xyz":
            Lr, Li = ca.Function("L", inputs, list(sym.loop(w, axis)))(*args)
            L_num = loop.loop_response([w], axis)[0]
            assert abs(float(Lr) + 1j * float(Li) - L_num) <= 1e-9 * abs(L_num)


@pytest.mark.slow
def test_pareto_front_with_the_joint_plane_separation_free(tmp_path):
    """The pareto kind with a geometry variable: every level is exactly feasible, and the
    verified designs carry the optimised separation (h within its bounds, the joints those of
    the hexapod parameters)."""
    import pandas as pd

    from vipopt.cli import main
    from vipopt.design_io import load_design

    root = Path(__file__).resolve().parents[1]
    (tmp_path / "d.toml").write_text((root / "studies" / "paper_design_parametric.toml").read_text())
    (tmp_path / "p.toml").write_text(
        '[study]\nkind = "pareto"\ndesign = "d.toml"\n[pareto]\nobjective = "min_isolation_peak"\n'
        'epsilon = "min_gain_margin_db"\nepsilon_values = [6.0, 8.0]\nstarts = 1\n'
        '[pareto.variables.strut_stiffness_n_per_m]\nlower = 2e4\nupper = 1e6\n'
        '[pareto.variables.strut_damping_n_s_per_m]\nlower = 50.0\nupper = 5e3\n'
        '[pareto.variables.array_damping_ratio]\nlower = 1e-3\nupper = 0.05\n'
        '[pareto.variables."struts.joint_plane_separation_m"]\nlower = 0.3\nupper = 0.45\n')
    assert main(["run", str(tmp_path / "p.toml"), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    table = pd.read_csv(tmp_path / "r" / "p" / "pareto.csv")
    assert table["feasible"].all()
    for i, h in enumerate(table["struts.joint_plane_separation_m"]):
        d = load_design(tmp_path / "r" / "p" / "designs" / f"level_{i:02d}.toml")
        assert d.struts.parametric and d.struts.joint_plane_separation_m == pytest.approx(h, rel=1e-9)
        assert 0.3 <= h <= 0.45
        assert evaluate(d).feasible
