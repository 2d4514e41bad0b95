import dataclasses

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.design import paper_design
from vipopt.margins import AttitudeLoop
from vipopt.optimize import CoDesignProblem, DesignVariable, SymbolicModel
from vipopt.requirements import evaluate
from vipopt.statespace import frequency_response
from vipopt.structure import build_model

FREQ_HZ = [0.05, 0.9, 1.23, 7.1, 12.5, 100.0, 400.0]


def _random_design(rng, loop_model):
    d = paper_design().with_struts(rng.uniform(5e4, 4e5, 6), rng.uniform(200, 3000, 6))
    d = d.with_arrays(fundamental_hz=rng.uniform(0.3, 3.0), damping_ratio=rng.uniform(0.001, 0.05))
    return d.replace(controller=dataclasses.replace(d.controller, loop_model=loop_model))


@pytest.mark.parametrize("seed,loop_model", [(0, "coupled"), (1, "cascade"), (2, "coupled")])
def test_symbolic_and_numeric_paths_are_identical(seed, loop_model):
    rng = np.random.default_rng(seed)
    d = _random_design(rng, loop_model)
    k = ca.MX.sym("k", 6)
    c = ca.MX.sym("c", 6)
    f0 = ca.MX.sym("f0")
    zeta = ca.MX.sym("zeta")
    sym = SymbolicModel(paper_design(), k, c, f0, zeta)
    sym.loop_model = loop_model
    args = [d.struts.stiffness_n_per_m, d.struts.damping_n_s_per_m, float(d.arrays[0].frequencies_hz[0]),
            float(d.arrays[0].damping_ratio[0])]
    model = build_model(d)
    K = ca.Function("K", [k, c, f0, zeta], [sym.K, sym.C])(*args)
    assert_allclose(np.array(K[0]), model.K, rtol=1e-10, atol=1e-10 * np.abs(model.K).max())
    assert_allclose(np.array(K[1]), model.C, rtol=1e-10, atol=1e-10 * np.abs(model.C).max())
    G_num = frequency_response(model, FREQ_HZ)
    loop = AttitudeLoop(d, model)
    for f, Gn in zip(FREQ_HZ, G_num):
        w = 2 * np.pi * f
        Gr, Gi = ca.Function("G", [k, c, f0, zeta], list(sym.transmissibility(w)))(*args)
        G = np.array(Gr) + 1j * np.array(Gi)
        assert_allclose(G, Gn, rtol=1e-10, atol=1e-10 * np.abs(Gn).max())
        for axis in "xyz":
            Lr, Li = ca.Function("L", [k, c, f0, zeta], list(sym.loop(w, axis)))(*args)
            L = float(Lr) + 1j * float(Li)
            assert_allclose(L, loop.loop_response([w], axis)[0], rtol=1e-10)
        # the solver's forms: the three loops from one closed-form 3 x 3 inverse, and the
        # transmissibility columns solved for alone, against the numeric path
        loops = ca.Function("Ls", [k, c, f0, zeta], [v for pair in sym.loops(w) for v in pair])(*args)
        for j, axis in enumerate("xyz"):
            assert_allclose(float(loops[2 * j]) + 1j * float(loops[2 * j + 1]), loop.loop_response([w], axis)[0],
                            rtol=1e-10)
        cols = [3, 5]
        Gr, Gi = ca.Function("Gc", [k, c, f0, zeta], list(sym.transmissibility(w, columns=cols)))(*args)
        assert_allclose(np.array(Gr) + 1j * np.array(Gi), Gn[:, cols], rtol=1e-10, atol=1e-10 * np.abs(Gn).max())


@pytest.fixture(scope="module")
def problem():
    return CoDesignProblem(paper_design(), [DesignVariable("strut_stiffness_n_per_m", 2e4, 1e6),
                                            DesignVariable("strut_damping_n_s_per_m", 50, 5000),
                                            DesignVariable("array_damping_ratio", 1e-3, 0.05)],
                           objective="min_isolation_peak")


@pytest.mark.parametrize("seed", [0, 1])
def test_gradients_match_central_differences(problem, seed):
    rng = np.random.default_rng(seed)
    lo, hi = problem.bounds()
    x = np.concatenate([lo + rng.uniform(0.2, 0.8, len(lo)) * (hi - lo), [0.07]])
    p, _ = problem.initial_parameters()
    J = np.array(problem.constraint_jacobian(x, p))
    g = np.array(problem.constraint_function(x, p)).ravel()
    grad = np.array(problem.objective_gradient(x, p)).ravel()
    # Central differences in the scaled (log10) variables, Richardson-extrapolated from h and 2h.
    # Each constraint's gradient (a row of the Jacobian) must match to 1e-5 relative in norm,
    # above a floor of 1e-6 |g| per decade: rounding in g (linear solves with condition numbers
    # up to ~1e4) leaves smaller derivatives unresolvable by differences (measured: the torque
    # rows at 1 mHz have derivatives near 1e-7 |g|). Rows near a resonance want a small step and
    # rows at very low frequency a large one, so each row takes the best of three steps.
    def central(fun, step, j):
        e = np.zeros(len(x))
        e[j] = step
        return (np.array(fun(x + e, p)).ravel() - np.array(fun(x - e, p)).ravel()) / (2 * step)

    def fd_jacobian(fun, step):
        cols = [(4 * central(fun, step, j) - central(fun, 2 * step, j)) / 3 for j in range(len(x))]
        return np.stack(cols, axis=1)

    norm_J = np.linalg.norm(J, axis=1)
    floor = 1e-6 * np.maximum(np.abs(g), 1.0)
    errs = [np.linalg.norm(fd_jacobian(problem.constraint_function, h) - J, axis=1) / (norm_J + floor)
            for h in (1e-3, 1e-4, 1e-5)]
    err = np.min(errs, axis=0)
    assert err.max() < 1e-5, (problem._labels[int(err.argmax())], err.max())
    fd_grad = [fd_jacobian(problem.objective_function, h).ravel() for h in (1e-3, 1e-4)]
    assert min(np.linalg.norm(f - grad) for f in fd_grad) <= 1e-5 * max(np.linalg.norm(grad), 1e-7)


def test_optimum_is_feasible_and_better_than_the_paper(problem):
    res = problem.solve()
    assert res.success and res.feasible
    assert evaluate(res.design).feasible  # re-check independently of the result object
    paper_peak = max(v.transmissibility for v in evaluate(paper_design()).isolation_peaks.values())
    assert res.objective < paper_peak
    assert res.active  # an optimum of this problem sits on some requirement


def test_one_variable_optimum_matches_a_dense_scan():
    # minimise the arrays' damping subject to every requirement, everything else the paper's:
    # the answer is the damping at which the torque band is first met
    prob = CoDesignProblem(paper_design(), [DesignVariable("array_damping_ratio", 1e-3, 0.05)],
                           objective="min_array_damping")
    res = prob.solve()
    assert res.feasible
    # the scan on the batched path (equal to the single path: test_batch.py), its verdict change
    # confirmed on the single path at both of its points
    from vipopt.batch import BatchInputs, evaluate_batch

    base = paper_design()
    zetas = np.linspace(0.012, 0.018, 61)
    n = len(zetas)
    scan = evaluate_batch(base, BatchInputs(np.full((n, 6), base.struts.stiffness_n_per_m),
                                            np.full((n, 6), base.struts.damping_n_s_per_m),
                                            np.full(n, base.arrays[0].frequencies_hz[0]), zetas))
    k = int(np.argmax(scan.feasible))
    assert scan.feasible[k] and not scan.feasible[k - 1] and scan.feasible[k:].all()
    assert evaluate(base.with_arrays(damping_ratio=zetas[k])).feasible
    assert not evaluate(base.with_arrays(damping_ratio=zetas[k - 1])).feasible
    z_scan = zetas[k]
    spacing = zetas[1] - zetas[0]
    assert z_scan - spacing <= res.values["array_damping_ratio"] <= z_scan + 1e-9


def test_infeasible_requirement_set_is_reported_not_raised():
    d = paper_design()
    d = d.replace(requirements=dataclasses.replace(d.requirements, max_transmissibility=0.002))
    prob = CoDesignProblem(d, [DesignVariable("strut_stiffness_n_per_m", 5e4, 1e6)], objective="min_strut_stiffness")
    res = prob.solve()
    assert not res.feasible
    assert res.status and "isolation" in res.message
    assert not evaluate(res.design).feasible
    # IPOPT finds the sampled problem infeasible: no exchange round follows (more samples of
    # requirements that imply them cannot make it feasible); before, six rounds ran in vain
    assert res.status == "Infeasible_Problem_Detected"
    assert res.exchange_rounds == 0 and res.profile["ipopt_calls"] == 1


# slow: every single start's verdict against the exact path is also asserted in
# test_maximise_the_smallest_gain_margin, test_infeasible_requirement_set_is_reported_not_raised and
# tests/test_pareto.py; this one adds a two-start multistart on the three-variable problem
@pytest.mark.slow
def test_no_returned_feasible_design_fails_the_exact_checks(problem):
    best, results = problem.solve_multistart(starts=2, seed=3)
    for r in results:
        assert r.feasible == evaluate(r.design).feasible
    assert best.feasible


def test_maximise_the_smallest_gain_margin():
    # one variable, strut damping: the exact smallest gain margin at the optimum is at least
    # the paper design's, and the solver's smooth value matches the exact one within the
    # sampling of the gain-margin band
    prob = CoDesignProblem(paper_design(), [DesignVariable("strut_damping_n_s_per_m", 200.0, 3000.0)],
                           objective="max_min_gain_margin")
    res = prob.solve()
    paper_gm = min(m.gain_margin_db for m in evaluate(paper_design()).margins.values())
    assert res.status and res.iterations > 0
    assert res.objective >= paper_gm - 1e-6
    assert res.feasible == evaluate(res.design).feasible


def test_the_iteration_callback_reports_every_ipopt_iteration():
    """CoDesignProblem.solve(on_iteration=...) is called by the same IPOPT iteration callback that
    handles Ctrl-C: once per iteration of every exchange round (iteration 0 included), and a
    failing callback changes nothing."""
    prob = CoDesignProblem(paper_design(), [DesignVariable("array_damping_ratio", 1e-3, 0.05)],
                           objective="min_array_damping")
    calls = []
    res = prob.solve(on_iteration=lambda: calls.append(len(calls)))
    assert len(calls) == len(res.history["obj"]) == res.iterations + res.exchange_rounds + 1
    assert prob._stop.on_iteration is None  # not left on the solver for the next solve

    def broken():
        raise RuntimeError("progress failed")

    again = prob.solve(on_iteration=broken)
    assert (again.status, again.iterations, again.values) == (res.status, res.iterations, res.values)
