"""The public API: what the package is for is at top level, and every result object has
.frame() (pandas, the vocabulary's columns), .to_json_dict() (JSON-ready) and a short repr."""

import json

import pandas as pd
import pytest

import vipopt
from vipopt.batch import inputs_from_designs


def test_top_level_exports_the_work():
    for name in ("CoDesignProblem", "OptimizationResult", "DesignVariable", "AttitudeLoop", "certify_design",
                 "load_study", "run_study", "BatchResult", "CmgCluster", "evaluate", "evaluate_batch",
                 "evaluate_points", "simulate", "requirement_set", "GROUPS"):
        assert name in vipopt.__all__ and hasattr(vipopt, name), name
    assert not hasattr(vipopt, "SolverFailed")  # never raised, so not offered
    assert all(hasattr(vipopt, n) for n in vipopt.__all__)


def _check(result, columns=()):
    frame = result.frame()
    assert isinstance(frame, pd.DataFrame) and len(frame)
    for c in columns:
        assert c in frame, c
    json.dumps(result.to_json_dict(), allow_nan=False)
    text = repr(result)
    assert len(text) < 240 and "\n" not in text, text
    return frame


@pytest.fixture(scope="module")
def design():
    return vipopt.paper_design()


def test_evaluation_and_margins(design):
    ev = vipopt.evaluate(design)
    _check(ev, ["isolation_rz", "gain_margin_y_db", "slack_torque_deviation_rz", "pass_gain_margin_x", "feasible",
                "phase_margin_z_deg", "bandwidth_x_hz"])
    _check(ev.margins["z"], ["gain_margin_db", "bandwidth_hz"])
    row = ev.requirements[0]
    json.dumps(row.to_json_dict(), allow_nan=False)
    assert repr(row).startswith("RequirementResult(isolation_x=")


def test_batch_result(design):
    br = vipopt.evaluate_batch(design, inputs_from_designs(design, [design, design.with_struts(2e5)]))
    frame = _check(br, ["isolation_x", "gain_margin_z_db", "closed_loop_spectral_abscissa_per_s", "feasible"])
    assert len(frame) == 2 and len(br) == 2


def test_certificate_and_simulation(design):
    cert = vipopt.certify_design(design, ("rz",))[0]
    _check(cert, ["certified_bound", "exact_peak"])
    sim = vipopt.simulate(design, duration_s=0.2, mounting="vip")
    _check(sim, ["time_s", "bus_rate_z_rad_s"])


def test_optimization_result(design):
    problem = vipopt.CoDesignProblem(design, [vipopt.DesignVariable("array_damping_ratio", 0.001, 0.05)],
                                     "min_array_damping")
    result = problem.solve()
    frame = _check(result, ["array_damping_ratio", "objective", "isolation_rz", "slack_gain_margin_y_db",
                            "feasible", "solver_status"])
    assert bool(frame.feasible.iloc[0]) == result.feasible


def test_smooth_constraint_slack_is_measured_to_the_binding_bound(design):
    import math

    problem = vipopt.CoDesignProblem(design, [vipopt.DesignVariable("array_damping_ratio", 0.001, 0.05)],
                                     "min_array_damping")
    rows = problem.solve().smooth_constraints
    iso = [r for r in rows if r["name"].startswith("isolation_")]
    assert iso and all(r["lower"] == -math.inf and r["slack"] == pytest.approx(r["upper"] - r["value"]) for r in iso)
    tq = [r for r in rows if r["name"].startswith("torque_deviation_")]
    assert all(r["slack"] == pytest.approx(min(r["value"] - r["lower"], r["upper"] - r["value"])) for r in tq)
    # the epigraph form keeps its real lower bound: t^2 - |G_ii|^2 >= 0
    epi = vipopt.CoDesignProblem(design, [vipopt.DesignVariable("array_damping_ratio", 0.001, 0.05)],
                                 "min_isolation_peak")
    rows = epi.solve().smooth_constraints
    iso = [r for r in rows if r["name"].startswith("isolation_")]
    assert iso and all(r["lower"] == 0.0 and r["upper"] == math.inf for r in iso)
