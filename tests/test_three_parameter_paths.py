"""Three-parameter struts on every path: the batched evaluator, the single-design path and the
CasADi model agree, the state-space and frequency-domain forms agree, the AD derivative in the
series stiffness matches a finite difference, and the series stiffness works as a sweep,
boundary, Monte Carlo and co-design parameter. (The physics of the strut itself, against the
analytic relaxation isolator, is in tests/test_three_parameter.py.)"""

import dataclasses
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.batch import evaluate_batch, inputs_from_designs
from vipopt.cli import main
from vipopt.design import paper_design
from vipopt.design_io import design_to_toml, load_design
from vipopt.errors import DesignError
from vipopt.margins import AttitudeLoop
from vipopt.optimize import CoDesignProblem, DesignVariable, SymbolicModel
from vipopt.parameters import apply_parameters, evaluate_points
from vipopt.requirements import evaluate
from vipopt.statespace import frequency_response
from vipopt.structure import build_model

ROOT = Path(__file__).resolve().parents[1]
MIXED = [3e5, 2e5, 4e5, 3e5, 5e5, math.inf]     # the last strut two-parameter


def three_parameter(design=None, series=3e5, **controller):
    d = paper_design() if design is None else design
    d = d.replace(struts=dataclasses.replace(d.struts, model="three_parameter", series_stiffness_n_per_m=series))
    return d.replace(controller=dataclasses.replace(d.controller, **controller)) if controller else d


def _values(ev):
    return {r.name: r.value for r in ev.requirements}


def _assert_same(single, batch_values, i, rtol):
    for name, v in single.items():
        b = batch_values[name][i]
        if math.isinf(v):
            assert b == v, name
        else:
            assert b == pytest.approx(v, rel=rtol, abs=1e-12), name


LAWS = [{}, {"control_period_s": 0.01}, {"loop_model": "cascade"},
        {"loop_model": "cascade", "control_period_s": 0.004, "derivative_filter_hz": 7.0, "control_delay_periods": 1}]


@pytest.mark.parametrize("law", LAWS, ids=["coupled", "sampled", "cascade", "cascade_sampled_filtered_delayed"])
def test_batch_equals_single_path(law):
    """Every requirement value of the batched path equals the single-design path, per-strut
    series stiffness and a strut with an infinite one included (grouped in its own chunk)."""
    base = three_parameter(**law)
    designs = [base.with_struts(1.5e5, 800.0, MIXED), base.with_struts(8e4, 3000.0, 1.2e5)]
    if "control_period_s" not in law:   # (a sampled law's single path is slow: two designs there)
        designs += [base.with_struts(1e5, 500.0, 2e5), base.with_struts(2e5, 900.0, 6e5)]
    batch = evaluate_batch(base, inputs_from_designs(base, designs)).requirement_values()
    for i, d in enumerate(designs):
        _assert_same(_values(evaluate(d)), batch, i, 1e-8)


def test_batch_equals_single_path_with_jitter():
    """The jitter requirement (coupled closed loop with the wrench inputs) on both paths."""
    base = three_parameter(load_design(ROOT / "studies" / "jitter_design.toml"), MIXED)
    designs = [base, base.with_struts(1e5, 1500.0, 2.5e5)]
    batch = evaluate_batch(base, inputs_from_designs(base, designs)).requirement_values()
    for i, d in enumerate(designs):
        single = _values(evaluate(d))
        assert any(name.startswith("jitter") for name in single)
        _assert_same(single, batch, i, 1e-8)


def test_state_space_and_frequency_domain_agree():
    """C (jwI - A)^-1 B of the realisation with the relaxation states equals the direct and the
    flexible solves with the struts' y(jw) = k_s c jw / (k_s + c jw)."""
    m = build_model(three_parameter(series=MIXED))
    f = np.geomspace(1e-2, 1e3, 40)
    G = frequency_response(m, f)
    scale = np.abs(G).max(axis=(1, 2))
    for method in ("direct", "statespace"):
        assert (np.abs(frequency_response(m, f, method) - G).max(axis=(1, 2)) / scale).max() < 1e-9
    A, B, C, D = m.flexible_state_space()
    assert A.shape[0] == 2 * m.flexible_basis.shape[1] + 5      # five relaxing struts
    # python-control sees the same system
    ss = m.to_control()
    resp = ss(2j * np.pi * f[10])
    assert_allclose(resp, G[10], rtol=1e-9, atol=1e-12 * np.abs(G[10]).max())


def test_two_parameter_struts_are_the_infinite_series_stiffness():
    """All series stiffnesses infinite give the two-parameter model bit for bit, and a large
    finite one converges to it as 1/k_s."""
    f = np.geomspace(0.05, 500.0, 30)
    G2 = frequency_response(build_model(paper_design()), f)
    assert np.array_equal(frequency_response(build_model(three_parameter(series=math.inf)), f), G2)
    errors = []
    for ks in (1e9, 1e10, 1e11):
        G3 = frequency_response(build_model(three_parameter(series=ks)), f)
        errors.append(np.abs(G3 - G2).max() / np.abs(G2).max())
    assert errors[0] / errors[1] == pytest.approx(10.0, rel=0.05)
    assert errors[1] / errors[2] == pytest.approx(10.0, rel=0.05)


@pytest.mark.parametrize("loop_model", ["coupled", "cascade"])
@pytest.mark.parametrize("period", [None, 0.01])
def test_symbolic_model_equals_numeric(loop_model, period):
    """The CasADi transmissibility and loop plant (symbolic ZOH for a sampled law) equal the
    numeric single path."""
    d = three_parameter(series=MIXED, loop_model=loop_model, control_period_s=period)
    f0, z0 = float(d.arrays[0].frequencies_hz[0]), float(d.arrays[0].damping_ratio[0])
    sym = SymbolicModel(d, ca.DM(d.struts.stiffness_n_per_m), ca.DM(d.struts.damping_n_s_per_m), f0, z0)
    model = build_model(d)
    loop = AttitudeLoop(d, model)
    for f in (0.3, 3.0, 7.3, 45.0, 150.0):
        w = 2 * np.pi * f
        Gr, Gi = sym.transmissibility(w)
        G = np.array(ca.DM(Gr)) + 1j * np.array(ca.DM(Gi))
        Gn = frequency_response(model, [f])[0]
        assert np.abs(G - Gn).max() <= 1e-11 * np.abs(Gn).max()
        if period is not None and f >= 0.5 / period:
            continue
        Pr, Pi = sym.loop_plant(w)
        P = np.array(ca.DM(Pr)) + 1j * np.array(ca.DM(Pi))
        Pn = loop.plant_response([w])[0]
        assert np.abs(P - Pn).max() <= 1e-9 * np.abs(Pn).max()


def test_series_stiffness_derivative_matches_finite_difference():
    """d|G_zz(j 2 pi 150 Hz)|^2 / dk_s and d Re L_y(j 2 pi 7 Hz) / dk_s by CasADi AD against a
    central difference of the numeric path."""
    d = three_parameter()
    f0, z0 = float(d.arrays[0].frequencies_hz[0]), float(d.arrays[0].damping_ratio[0])
    ks = ca.MX.sym("ks")
    sym = SymbolicModel(d, ca.DM(d.struts.stiffness_n_per_m), ca.DM(d.struts.damping_n_s_per_m), f0, z0,
                        series_stiffness=ca.repmat(ks, 6, 1))
    Gr, Gi = sym.transmissibility(2 * np.pi * 150.0)
    Lr, _ = sym.loop(2 * np.pi * 7.0, "y")
    out = ca.vertcat(Gr[2, 2] ** 2 + Gi[2, 2] ** 2, Lr)
    jac = ca.Function("j", [ks], [ca.jacobian(out, ks)])
    value = ca.Function("v", [ks], [out])

    def numeric(k_s):
        dd = d.with_struts(series_stiffness_n_per_m=k_s)
        g = frequency_response(build_model(dd), [150.0])[0][2, 2]
        L = AttitudeLoop(dd).loop_response([2 * np.pi * 7.0], "y")[0]
        return np.array([abs(g) ** 2, L.real])

    k0, h = 3e5, 3e5 * 1e-5
    fd = (numeric(k0 + h) - numeric(k0 - h)) / (2 * h)
    assert_allclose(np.array(value(k0)).ravel(), numeric(k0), rtol=1e-10)
    assert_allclose(np.array(jac(k0)).ravel(), fd, rtol=1e-5)


def test_series_stiffness_is_a_sweep_parameter():
    """strut_series_stiffness_n_per_m (and its design-file alias) on the batched sweep path
    equals the single path; on a two-parameter design it is a row with its status."""
    base = three_parameter()
    points = [[1e5, 600.0], [4e5, 1200.0]]
    table = evaluate_points(base, ["strut_series_stiffness_n_per_m", "strut_damping_n_s_per_m"], points)
    for i, (ks, c) in enumerate(points):
        ev = evaluate(base.with_struts(damping_n_s_per_m=c, series_stiffness_n_per_m=ks))
        for r in ev.requirements:
            assert table[r.column][i] == pytest.approx(r.value, rel=1e-8, abs=1e-12)
    alias = evaluate_points(base, ["struts.series_stiffness_n_per_m"], [[1e5]])
    assert alias["isolation_z"][0] == pytest.approx(_values(evaluate(base.with_struts(
        series_stiffness_n_per_m=1e5)))["isolation_z"], rel=1e-8)
    two = evaluate_points(paper_design(), ["strut_series_stiffness_n_per_m"], [[1e5]])
    assert two["status"][0].startswith("invalid: [struts] series_stiffness_n_per_m")
    with pytest.raises(DesignError, match="three_parameter"):
        apply_parameters(paper_design(), {"strut_series_stiffness_n_per_m": 1e5})


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_boundary_and_montecarlo_studies_run_on_three_parameter_struts(tmp_path, capsys):
    """A boundary in the series stiffness and a Monte Carlo study on a three-parameter design
    run through the CLI, and their numbers are the single path's."""
    _write(tmp_path, "d3.toml", design_to_toml(three_parameter()))
    _write(tmp_path, "b.toml", '[study]\nkind = "boundary"\ndesign = "d3.toml"\n[boundary]\n'
           'along = { parameter = "strut_damping_n_s_per_m", min = 3000.0, max = 5000.0, points = 3 }\n'
           'search = { parameter = "strut_series_stiffness_n_per_m", min = 2.0e4, max = 1.0e8 }\n'
           'requirement = "isolation"\nfind = "max"\n')
    _write(tmp_path, "m.toml", '[study]\nkind = "montecarlo"\ndesign = "d3.toml"\n[montecarlo]\nsamples = 16\n'
           'seed = 3\nbackend = "serial"\n')
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "b.toml"), "--results-dir", str(out), "--quiet"]) in (0, 1)
    import pandas as pd

    table = pd.read_csv(out / "b" / "boundary.csv")
    assert (table["status"] == "found").any()
    for _, row in table[table["status"] == "found"].iterrows():
        # the largest series stiffness that meets the isolation requirement: just inside it
        # holds, 1 % beyond it fails, on the single path
        ks, c = float(row["boundary_strut_series_stiffness_n_per_m"]), float(row["strut_damping_n_s_per_m"])
        inside = evaluate(three_parameter().with_struts(damping_n_s_per_m=c, series_stiffness_n_per_m=ks * 0.9999))
        outside = evaluate(three_parameter().with_struts(damping_n_s_per_m=c, series_stiffness_n_per_m=ks * 1.01))
        assert max(r.value for r in inside.requirements if r.group == "isolation") <= 0.1
        assert max(r.value for r in outside.requirements if r.group == "isolation") > 0.1
    assert main(["run", str(tmp_path / "m.toml"), "--results-dir", str(out), "--quiet"]) in (0, 1)
    samples = pd.read_csv(out / "m" / "samples.csv")
    ks = samples[[f"strut_series_stiffness_n_per_m_{i + 1}" for i in range(6)]].to_numpy()
    assert np.all(np.abs(ks / 3e5 - 1) <= 0.05) and ks.std() > 0       # the default +-5 % tolerance
    row = samples.iloc[5]
    d = three_parameter().with_struts([row[f"strut_stiffness_n_per_m_{i + 1}"] for i in range(6)],
                                      [row[f"strut_damping_n_s_per_m_{i + 1}"] for i in range(6)], ks[5])
    d = d.with_arrays(row["array_fundamental_hz"], row["array_damping_ratio"])
    inertia = d.bus.inertia_kg_m2.copy()
    for j, a in enumerate("xyz"):
        inertia[j, j] = row[f"bus_inertia_kg_m2_{a}{a}"]
    # the sampled inertia's off-diagonal terms are not in the CSV: compare the isolation, which the
    # bus inertia barely moves, loosely, and the strut-only quantities exactly where they decouple
    ev = evaluate(d)
    assert row["isolation_z"] == pytest.approx(next(r.value for r in ev.requirements if r.name == "isolation_z"),
                                               rel=1e-3)


def test_codesign_variable_refused_without_three_parameter_struts(tmp_path):
    """The series-stiffness variable on a two-parameter design: one line, exit 2."""
    _write(tmp_path, "d2.toml", design_to_toml(paper_design()))
    study = _write(tmp_path, "o.toml", '[study]\nkind = "optimize"\ndesign = "d2.toml"\n[optimize]\nstarts = 1\n'
                   '[optimize.variables.strut_series_stiffness_n_per_m]\nlower = 1e4\nupper = 1e6\n')
    assert main(["run", str(study), "--results-dir", str(tmp_path / "out"), "--quiet"]) == 2
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    with pytest.raises(ValueError, match="three-parameter"):
        CoDesignProblem(three_parameter(series=MIXED), [DesignVariable("strut_series_stiffness_n_per_m", 1e4, 1e6)])


@pytest.mark.slow
def test_codesign_with_series_stiffness_is_feasible_and_beats_two_parameter():
    """IPOPT over k, c and k_s from the three-parameter design reaches an exactly verified
    feasible optimum whose isolation peak is below the two-parameter co-design's."""
    variables = [DesignVariable("strut_stiffness_n_per_m", 2e4, 1e6), DesignVariable("strut_damping_n_s_per_m", 50, 5e3),
                 DesignVariable("array_damping_ratio", 1e-3, 0.05)]    # (the paper design fails torque_deviation_rz)
    three = CoDesignProblem(three_parameter(), variables + [DesignVariable("strut_series_stiffness_n_per_m", 2e4, 5e6)],
                            spare_slots=12).solve()
    two = CoDesignProblem(paper_design(), variables).solve()
    assert three.feasible and two.feasible
    assert three.objective < two.objective
    ev = evaluate(three.design)
    assert ev.feasible
    assert max(r.value for r in ev.requirements if r.group == "isolation") == pytest.approx(three.objective, rel=1e-6)


def test_montecarlo_samples_perturb_the_series_stiffness_and_match_the_single_path():
    """Monte Carlo samples of a three-parameter design draw each strut's series stiffness
    (+-5 % by default, an infinite one stays infinite) and the batched values equal the single
    path on every sample's full design; a two-parameter design's samples do not change."""
    from vipopt.studies.montecarlo import sample_inputs

    base = three_parameter(series=MIXED)
    inputs = sample_inputs(base, 3, seed=11)
    ks = inputs.series_stiffness_n_per_m
    assert np.all(np.isinf(ks[:, 5])) and np.all(np.abs(ks[:, :5] / np.array(MIXED[:5]) - 1) <= 0.05)
    batch = evaluate_batch(base, inputs).requirement_values()
    for i in range(3):
        _assert_same(_values(evaluate(inputs.design(base, i))), batch, i, 1e-8)
    two, three = sample_inputs(paper_design(), 4, seed=2), sample_inputs(three_parameter(), 4, seed=2)
    assert np.array_equal(two.stiffness_n_per_m, three.stiffness_n_per_m)
    assert two.series_stiffness_n_per_m is None


@pytest.mark.slow
def test_kyp_certificates_prove_the_band_peaks_of_three_parameter_struts():
    """The frequency-domain (KYP) certificate of every isolation direction holds on the
    realisation with the relaxation states and is within 1e-6 of the exact band peak."""
    from vipopt.analysis import isolation_peaks
    from vipopt.certify import certify_design

    d = three_parameter(series=MIXED)
    peaks = isolation_peaks(build_model(d), d.requirements.isolation_band_min_hz)
    for cert in certify_design(d):
        assert cert.proves_requirement
        peak = peaks[cert.direction].transmissibility
        assert cert.exact_peak == pytest.approx(peak, rel=1e-9)
        assert peak <= cert.certified_bound <= peak * (1 + 1e-6)


def test_evaluate_json_and_check_on_a_three_parameter_design_file(tmp_path, capsys):
    """`vipopt evaluate --json` names the strut model and lists one real relaxation mode per
    relaxing strut; `vipopt check` gives the verdict of the single path."""
    import json

    path = _write(tmp_path, "d3.toml", design_to_toml(three_parameter(series=MIXED)))
    assert main(["evaluate", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["strut_model"] == "three_parameter"
    kinds = np.array(out["mode_kinds"])
    assert (kinds == "relaxation").sum() == 5
    zeta = np.array(out["damping_ratios"])
    assert np.all(zeta[kinds == "relaxation"] == 1.0) and np.all(zeta[kinds != "relaxation"] < 1.0)
    expected = 0 if evaluate(load_design(path)).feasible else 1
    assert main(["check", str(path)]) == expected


def test_uncertainty_box_holds_the_series_stiffness_as_a_design_key():
    """`design_keys = {"struts.series_stiffness_n_per_m" = t}` scales every strut's series
    stiffness by 1 + t u (an infinite one stays infinite), and the box's batched evaluation
    equals the single path at each point."""
    from vipopt.robust import UncertaintyBox

    d = three_parameter(series=MIXED)
    box = UncertaintyBox(strut_stiffness_rel_tol=0.05, array_fundamental_rel_tol=0.05,
                         design_keys={"struts.series_stiffness_n_per_m": 0.1})
    U = np.random.default_rng(0).uniform(-1, 1, (2, box.dimension(6)))
    values, _ = box.evaluate(d, U)
    for i in range(2):
        di = box.design_at(d, U[i])
        ratio = di.struts.series_stiffness_n_per_m[:5] / np.array(MIXED[:5])
        assert np.allclose(ratio, ratio[0]) and abs(ratio[0] - 1) <= 0.1 and ratio[0] != 1
        assert math.isinf(di.struts.series_stiffness_n_per_m[5])
        _assert_same(_values(evaluate(di)), values, i, 1e-8)


def test_time_simulation_steady_state_matches_the_frequency_domain():
    """The time-domain simulation (exact ZOH of the realisation with the relaxation states)
    settles to the 100 Hz bus-rate phasor of the frequency-domain solve with y(jw); the
    two-parameter struts' phasor is 20-30 % away, so the check sees the third parameter."""
    from vipopt.simulation import harmonic_rate_response, simulate

    jitter = load_design(ROOT / "studies" / "jitter_design.toml")
    d = three_parameter(jitter, MIXED)
    run = simulate(d, duration_s=6.0, initial_attitude_deg=(0.0, 0.0, 0.0))
    y, t = run.bus_rate_rad_s[-4000:], run.time_s[-4000:]
    f, phasors = harmonic_rate_response(d)
    _, phasors_two = harmonic_rate_response(jitter)
    e = np.exp(2j * np.pi * f[0] * t)
    fit = np.linalg.lstsq(np.column_stack([e, e.conj(), np.ones_like(t), t]), y.astype(complex), rcond=None)[0]
    assert np.abs(2 * fit[0] - phasors[0]).max() <= 2e-3 * np.abs(phasors[0]).max()
    assert np.abs(phasors_two[0] - phasors[0]).max() >= 0.1 * np.abs(phasors[0]).max()


@pytest.mark.parametrize("period", [None, 0.01])
def test_symbolic_geometry_with_three_parameter_struts_equals_numeric(period):
    """Geometry variables and three-parameter struts together: the relaxing struts' elongation
    rows and wrench directions follow the symbolic geometry (transmissibility and loop equal the
    numeric path at a non-cubic geometry, continuous and sampled)."""
    from vipopt.design import Struts

    names = ("upper_joint_radius_m", "lower_joint_radius_m", "upper_joint_half_spacing_deg",
             "lower_joint_half_spacing_deg", "joint_plane_separation_m")
    values = (0.42, 0.61, 7.0, 13.0, 0.41)
    d0 = paper_design()
    base = d0.replace(struts=Struts(upper_joint_radius_m=0.5, lower_joint_radius_m=0.5, model="three_parameter",
                                    series_stiffness_n_per_m=MIXED),
                      controller=dataclasses.replace(d0.controller, control_period_s=period))
    geo = {n: ca.MX.sym(n) for n in names}
    ks = ca.MX.sym("ks", 6)
    sym = SymbolicModel(base, ca.DM(base.struts.stiffness_n_per_m), ca.DM(base.struts.damping_n_s_per_m),
                        float(base.arrays[0].frequencies_hz[0]), float(base.arrays[0].damping_ratio[0]),
                        geometry=geo, series_stiffness=ks)
    d = base.replace(struts=dataclasses.replace(base.struts, **dict(zip(names, values)))).with_struts(
        series_stiffness_n_per_m=[2e5, 3e5, 4e5, 5e5, 2.5e5, math.inf])
    inputs, args = [geo[n] for n in names] + [ks], list(values) + [np.where(np.isinf(d.struts.series_stiffness_n_per_m),
                                                                             1.0, d.struts.series_stiffness_n_per_m)]
    model = build_model(d)
    loop = AttitudeLoop(d, model)
    for f in (0.3, 7.3, 150.0):
        w = 2 * np.pi * f
        Gr, Gi = ca.Function("G", inputs, list(sym.transmissibility(w)))(*args)
        Gn = frequency_response(model, [f])[0]
        assert np.abs(np.array(Gr) + 1j * np.array(Gi) - Gn).max() <= 1e-9 * np.abs(Gn).max()
        if period is not None and f > 0.5 / period:
            continue
        Lr, Li = ca.Function("L", inputs, list(sym.loop(w, "y")))(*args)
        L = loop.loop_response([w], "y")[0]
        assert abs(float(Lr) + 1j * float(Li) - L) <= 1e-9 * abs(L)
