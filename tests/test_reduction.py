"""Modal truncation of the array modes (vipopt.reduction): the physics of docs/model.md,
"Modal truncation of the arrays", and the full-model re-check.

The references are analytic: the Schur complement of the array modes (derived in
docs/model.md), the exact zero-frequency limit of hybrid coordinates, and the 1/w_k^2 law of
a dropped mode's error well below its frequency.
"""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from vipopt.cli import main
from vipopt.design import ModalReduction, paper_design
from vipopt.errors import DesignError
from vipopt.reduction import (apparent_mass_change, lift_design, reduce_design, requirement_errors, select_modes,
                              truncate_arrays)
from vipopt.requirements import evaluate
from vipopt.statespace import frequency_response
from vipopt.structure import build_model

TWO_PI = 2 * math.pi


def _many_mode_design(m=8, reduction=None):
    """The paper design with m cantilever modes per array (geometric frequencies from 1.02 Hz)."""
    d = paper_design()
    f = 1.02 * 1.6 ** np.arange(m)
    arrays = tuple(dataclasses.replace(a, frequencies_hz=f, damping_ratio=np.full(m, 0.007), mode_kinds=None)
                   for a in d.arrays)
    return d.replace(arrays=arrays, reduction=reduction)


def _all(design):
    return [np.arange(a.mode_count) for a in design.arrays]


def test_nothing_dropped_is_the_full_model_bit_for_bit():
    d = _many_mode_design(4)
    r = truncate_arrays(d, _all(d))            # every array rewritten as explicit P_f, H_f
    assert all(a.mode_kinds is None and a.fe_modes is None for a in r.arrays)
    full, red = build_model(d), build_model(r)
    for name in ("M", "C", "K", "K_e", "C_e", "U"):
        assert np.array_equal(getattr(full, name), getattr(red, name)), name
    ev_f, ev_r = evaluate(d), evaluate(r)
    for a, b in zip(ev_f.requirements, ev_r.requirements):
        assert a.value == b.value or abs(a.value - b.value) <= 1e-14 * abs(a.value), a.name
    # min_participation = 0 keeps every mode: reduce_design drops nothing
    assert not any(reduce_design(d, ModalReduction(band_max_hz=1.0, min_participation=0.0)).dropped)


def _schur_on_rigid(model, w):
    Z = model.K - w * w * model.M + 1j * w * model.C
    r, q = slice(0, 12), slice(12, None)
    return Z[r, r] - Z[r, q] @ np.linalg.solve(Z[q, q], Z[q, r])


def test_dropped_modes_change_only_the_bus_apparent_mass_by_the_derived_term():
    # docs/model.md, "Modal truncation of the arrays": Z_full - Z_reduced (array modes condensed)
    # = -w^2 sum_dropped L_k L_k^T w^2 / D_k on the bus block, nothing elsewhere
    d = _many_mode_design(6)
    kept = [np.array([0, 1, 3]), np.array([0, 2]), np.array([0, 1, 2, 5])]
    full, red = build_model(d), build_model(truncate_arrays(d, kept))
    for f_hz in (0.3, 3.0, 17.0, 140.0):
        w = TWO_PI * f_hz
        diff = _schur_on_rigid(full, w) - _schur_on_rigid(red, w)
        expected = np.zeros((12, 12), complex)
        expected[6:12, 6:12] = -w * w * apparent_mass_change(d, kept, f_hz)
        scale = np.abs(expected).max()
        assert scale > 0
        np.testing.assert_allclose(diff, expected, rtol=0, atol=1e-9 * scale)


def test_zero_frequency_is_exact():
    d = _many_mode_design(6)
    kept = [np.array([0])] * 3                 # every array down to its fundamental
    assert np.abs(apparent_mass_change(d, kept, 0.0)).max() == 0.0
    G_full = frequency_response(build_model(d), [0.0])
    G_red = frequency_response(build_model(truncate_arrays(d, kept)), [0.0])
    np.testing.assert_allclose(G_red, G_full, rtol=0, atol=1e-12 * np.abs(G_full).max())
    assert np.abs(G_full).max() > 0.1          # the bus's rigid-body share of the load, not zero


def test_error_falls_with_the_cutoff():
    d = _many_mode_design(10)                  # modes 1.02 Hz ... 70 Hz
    f = np.array([0.5, 1.0, 2.0])
    G_full = frequency_response(build_model(d), f)
    errors = []
    for cutoff in (3.0, 10.0, 30.0, 80.0):
        kept = [np.flatnonzero(a.frequencies_hz < cutoff) for a in d.arrays]
        G = frequency_response(build_model(truncate_arrays(d, kept)), f)
        errors.append(np.abs(G - G_full).max() / np.abs(G_full).max())
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] == 0.0 or errors[-1] < 1e-12   # nothing dropped below 80 Hz


def test_a_dropped_mode_error_follows_one_over_its_frequency_squared():
    # well below w_k the apparent-mass change is L_k L_k^T (w/w_k)^2 (1 + O(w^2/w_k^2)), so the
    # response error of dropping mode k falls 4x when w_k doubles
    base = _many_mode_design(3)
    f = np.array([1.5, 2.0])
    errs = []
    for f_top in (60.0, 120.0, 240.0):
        arrays = tuple(dataclasses.replace(a, frequencies_hz=np.array([1.02, 4.86, f_top])) for a in base.arrays)
        d = base.replace(arrays=arrays)
        kept = [np.array([0, 1])] * 3
        G_full = frequency_response(build_model(d), f)
        G_red = frequency_response(build_model(truncate_arrays(d, kept)), f)
        errs.append(np.abs(G_red - G_full).max())
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.02)


def test_selection_rule():
    d = _many_mode_design(10)
    spec = ModalReduction(band_max_hz=5.0, cutoff_factor=2.0, min_participation=1.1)   # above 1: none by participation
    kept, cutoff, band = select_modes(d, spec)
    assert cutoff == 10.0 and band == (5.0, "[reduction] band_max_hz")
    for a, k in zip(d.arrays, kept):
        np.testing.assert_array_equal(k, np.flatnonzero(a.frequencies_hz < 10.0))
    spec = ModalReduction(band_max_hz=0.1, cutoff_factor=1.0, min_participation=1.1)    # below every mode
    kept, _, _ = select_modes(d, spec)
    assert [list(k) for k in kept] == [[0]] * 3                                          # the fundamental stays
    spec = ModalReduction(band_max_hz=0.1, cutoff_factor=1.0, min_participation=0.02)
    kept, _, _ = select_modes(d, spec)
    from vipopt.arrays import modal_participation
    score = modal_participation(d.arrays[0]).score
    np.testing.assert_array_equal(kept[0], np.flatnonzero((score >= 0.02) | (np.arange(10) == 0)))
    # the default band edge: the isolator's highest suspension mode (about 12.4 Hz on the paper design)
    red = reduce_design(d)
    assert red.band_source == "highest suspension mode (arrays rigid)" and 10 < red.band_max_hz < 15


def test_lift_carries_a_reduced_point_back_to_the_full_model():
    d = _many_mode_design(6)
    red = reduce_design(d, ModalReduction(band_max_hz=2.0, min_participation=1.1))
    assert any(red.dropped)
    point = red.design.with_arrays(fundamental_hz=0.5, damping_ratio=0.02).with_struts(2e5, 500.0)
    lifted = lift_design(red, point)
    expected = d.with_arrays(fundamental_hz=0.5, damping_ratio=0.02).with_struts(2e5, 500.0)
    for a, b in zip(lifted.arrays, expected.arrays):
        np.testing.assert_allclose(a.frequencies_hz, b.frequencies_hz, rtol=1e-15)
        np.testing.assert_array_equal(a.damping_ratio, b.damping_ratio)
    np.testing.assert_array_equal(lifted.struts.stiffness_n_per_m, expected.struts.stiffness_n_per_m)


def test_recheck_catches_a_verdict_the_reduction_changes():
    # Drop the paper arrays' 2nd and 3rd modes (4.86, 6.35 Hz, next to the 7.3 Hz rocking modes
    # that set the x/y gain margins) and put the gain-margin limit between the two models' values:
    # the reduced model then passes where the full one fails, and the re-check must say so.
    d = paper_design()
    spec = ModalReduction(band_max_hz=1.0, cutoff_factor=1.5, min_participation=1.1)
    red = reduce_design(d, spec)
    assert red.dropped == (2, 2, 2)
    ev_r, ev_f = evaluate(red.design), evaluate(d)
    gm = {r.name: (r.value, f.value) for r, f in zip(ev_r.requirements, ev_f.requirements)
          if r.group == "gain_margin"}
    name, (v_r, v_f) = max(gm.items(), key=lambda kv: abs(kv[1][0] - kv[1][1]))
    assert abs(v_r - v_f) > 0.1                # the dropped modes move this margin by more than 0.1 dB
    limit = 0.5 * (v_r + v_f)
    req = dataclasses.replace(d.requirements, min_gain_margin_db=limit, max_torque_deviation=10.0,
                              max_transmissibility=10.0)
    d2 = d.replace(requirements=req, reduction=spec)
    ev_r, ev_f = evaluate(reduce_design(d2).design), evaluate(d2)
    errors = requirement_errors(ev_r, ev_f)
    assert name in errors["requirements_with_changed_verdict"]
    row = next(r for r in errors["requirements"] if r["requirement"] == name)
    assert row["absolute_error"] == pytest.approx(abs(v_r - v_f), rel=1e-12)
    assert row["relative_error"] == pytest.approx(abs(v_r - v_f) / abs(v_f), rel=1e-12)
    assert (v_r > limit) == row["reduced_pass"] and (v_f > limit) == row["full_pass"]


def _design_file(tmp_path, reduction_text):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "studies" / "paper_design.toml").read_text()
    p = tmp_path / "reduced.toml"
    p.write_text(text + "\n[reduction]\n" + reduction_text + "\n")
    return p


@pytest.mark.parametrize("text, key, expected", [
    ("cutoff_factor = 0.5", "[reduction] cutoff_factor", "a factor of at least 1"),
    ("min_participation = -0.1", "[reduction] min_participation", "non-negative values"),
    ("band_max_hz = 0.0", "[reduction] band_max_hz", "positive values"),
    ("verify_points = 0", "[reduction] verify_points", "a whole number of points from 1 to 10000"),
    ("cutoff_hz = 30.0", "[reduction] cutoff_hz", "unknown key"),
])
def test_bad_reduction_input_is_refused_in_one_line(tmp_path, capsys, text, key, expected):
    path = _design_file(tmp_path, text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(path) in err and key in err and expected in err


def test_check_reports_the_recheck_and_exits_by_the_full_model(tmp_path, capsys):
    # the paper design fails its torque deviation on both models (0.215 > 0.1)
    path = _design_file(tmp_path, "band_max_hz = 1.0\ncutoff_factor = 1.5\nmin_participation = 1.1")
    assert main(["check", str(path)]) == 1
    out = capsys.readouterr().out
    assert "reduction: 3 of 9 array modes kept" in out and "re-checked on the full model: verdict agrees" in out


@pytest.mark.slow
def test_evaluate_study_records_the_recheck_in_run_json(tmp_path):
    from vipopt.studies.spec import load_study, run_study

    design = _design_file(tmp_path, "band_max_hz = 1.0\ncutoff_factor = 1.5\nmin_participation = 1.1")
    study = tmp_path / "ev.toml"
    study.write_text(f'[study]\nkind = "evaluate"\ndesign = "{design.name}"\nname = "ev"\n'
                     "[evaluate]\npoints = 50\n")
    out = run_study(load_study(study), tmp_path / "results", quiet=True)
    run = json.loads((out / "run.json").read_text())
    red = run["reduction"]
    assert red["applied"] and red["modes_full"] == 9 and red["modes_reduced"] == 3
    v = red["verification"]
    assert v["checked"] == "the design" and not v["full_feasible"]
    names = {r["requirement"] for r in v["requirements"]}
    assert "torque_deviation_rz" in names and all("absolute_error" in r for r in v["requirements"])
    assert run["verdict"]["feasible"] is False


def test_a_kind_without_a_recheck_runs_on_the_full_model():
    from types import SimpleNamespace

    from vipopt.studies.verify import unsupported

    assert "no full-model re-check" in unsupported(SimpleNamespace(kind="montecarlo", options={}))
    axis = SimpleNamespace(parameter="arrays.mass_kg")
    assert "arrays.mass_kg" in unsupported(SimpleNamespace(kind="sweep", options={"axes": [axis]}))


def test_reduction_section_round_trips_through_show(tmp_path):
    from vipopt.design_io import design_to_toml, load_design

    d = load_design(_design_file(tmp_path, "cutoff_factor = 3.0\nmin_participation = 0.05"))
    assert d.reduction == ModalReduction(cutoff_factor=3.0, min_participation=0.05)
    p = tmp_path / "again.toml"
    p.write_text(design_to_toml(d))
    assert load_design(p).reduction == d.reduction
    with pytest.raises(DesignError):
        ModalReduction(cutoff_factor=math.nan)


def _study(tmp_path, design, kind, body):
    p = tmp_path / f"{kind}.toml"
    p.write_text(f'[study]\nkind = "{kind}"\ndesign = "{design.name}"\nname = "{kind}"\n[{kind}]\n{body}\n')
    return p


def test_sweep_and_boundary_record_their_recheck(tmp_path):
    # 3 arrays x 8 modes (1.02 ... 27 Hz), band edge 3 Hz: the modes above 6 Hz are dropped
    from vipopt.studies.spec import load_study, run_study

    text = (Path(__file__).resolve().parents[1] / "studies" / "paper_design.toml").read_text()
    f = [1.02 * 1.6 ** k for k in range(8)]
    text = (text.replace("frequencies_hz = [1.02, 4.86, 6.35]", f"frequencies_hz = {f}")
            .replace("damping_ratio = [0.007, 0.007, 0.007]", "damping_ratio = 0.007"))
    text = "\n".join(line for line in text.splitlines() if not line.startswith("mode_kinds"))
    design = tmp_path / "d.toml"
    design.write_text(text + "\n[reduction]\nband_max_hz = 3.0\nverify_points = 3\n")
    sw = _study(tmp_path, design, "sweep", 'x = { parameter = "strut_damping_n_s_per_m", min = 200.0, '
                'max = 3000.0, points = 6 }\nworkers = 1')
    bd = _study(tmp_path, design, "boundary", 'along = { parameter = "array_fundamental_hz", min = 0.5, max = 2.0, '
                'points = 2 }\nsearch = { parameter = "strut_damping_n_s_per_m", min = 100.0, max = 5000.0 }\n'
                'requirement = "gain_margin"\nfind = "min"\nscan_points = 6\nworkers = 1')
    out = run_study(load_study(sw), tmp_path / "r", quiet=True)
    run = json.loads((out / "run.json").read_text())
    assert "## Model reduction" in (out / "summary.md").read_text()
    v = run["reduction"]["verification"]
    assert run["reduction"]["modes_reduced"] == 18 and len(v["points"]) == 3
    assert v["verdicts_changed"] == 0 and 0 < v["max_relative_error"] < 1e-2
    run = json.loads((run_study(load_study(bd), tmp_path / "r", quiet=True) / "run.json").read_text())
    v = run["reduction"]["verification"]
    assert v["boundaries_checked"] == 2 and v["boundaries_bracketed_on_full_model"] == 2
    for p in v["points"]:
        lo, hi = p["full_bracket"]
        assert lo < hi and p["full_holds_at_bracket_ends" if "full_holds_at_bracket_ends" in p else
                              "full_holds_at_high"] in ([False, True], True)


def test_design_files_of_an_optimum_are_rechecked_on_the_full_model(tmp_path):
    # what the optimize and pareto kinds leave behind, without running IPOPT: a reduced point's file
    from types import SimpleNamespace

    from vipopt.design_io import design_to_toml
    from vipopt.studies.verify import verify_design_files

    d = _many_mode_design(4, ModalReduction(band_max_hz=2.0, min_participation=1.1))   # drops the 4.2 Hz mode
    red = reduce_design(d)
    assert red.dropped == (1, 1, 1)
    point = red.design.with_struts(1.2e5, 900.0).with_arrays(damping_ratio=0.01)
    (tmp_path / "optimum_design.toml").write_text(design_to_toml(point))
    info = {"verdict": {"text": "optimum feasible", "feasible": True}}
    result, final = verify_design_files(SimpleNamespace(kind="optimize"), red, tmp_path, info)
    row = result["designs"][0]
    full = evaluate(lift_design(red, point))
    assert row["full_feasible"] == full.feasible and final["feasible"] == (full.feasible and True)
    lifted = (tmp_path / row["full_model_file"])
    from vipopt.design_io import load_design
    again = load_design(lifted)
    assert [a.mode_count for a in again.arrays] == [4, 4, 4]
    assert {r["requirement"]: r["full"] for r in row["requirements"]}["isolation_rz"] == pytest.approx(
        next(r.value for r in full.requirements if r.name == "isolation_rz"), rel=1e-12)


def test_lift_keeps_the_dropped_modes_own_damping_when_the_point_leaves_it():
    d = _many_mode_design(6)
    arrays = tuple(dataclasses.replace(a, damping_ratio=np.array([0.007] * 3 + [0.02, 0.03, 0.04]))
                   for a in d.arrays)
    d = d.replace(arrays=arrays)
    red = reduce_design(d, ModalReduction(band_max_hz=1.5, min_participation=1.1))   # keeps modes 1-3 (< 3 Hz)
    assert [len(k) for k in red.kept] == [3, 3, 3]
    lifted = lift_design(red, red.design.with_struts(2e5, 600.0))
    for a, b in zip(lifted.arrays, d.arrays):
        np.testing.assert_array_equal(a.damping_ratio, b.damping_ratio)


def test_fe_arrays_truncate_to_their_own_columns():
    # studies/fe/: 12 synthetic FE modes per array up to 57.5 Hz (not flight data)
    from vipopt.design_io import load_design

    d = load_design(Path(__file__).resolve().parents[1] / "studies" / "fe" / "paper_design_fe.toml")
    assert all(a.fe_modes is not None for a in d.arrays)
    full, same = build_model(d), build_model(truncate_arrays(d, _all(d)))
    for name in ("M", "C", "K"):
        assert np.array_equal(getattr(full, name), getattr(same, name)), name
    red = reduce_design(d)                     # default rule: below 2 x 12.4 Hz, participation >= 1 %
    for a, k in zip(d.arrays, red.kept):
        f = a.frequencies_hz
        assert set(np.flatnonzero(f < red.cutoff_hz)) <= set(k)
        assert len(k) < a.mode_count
    kept = red.kept
    f_hz = 20.0
    diff = _schur_on_rigid(full, TWO_PI * f_hz) - _schur_on_rigid(build_model(red.design), TWO_PI * f_hz)
    expected = -(TWO_PI * f_hz) ** 2 * apparent_mass_change(d, kept, f_hz)
    np.testing.assert_allclose(diff[6:12, 6:12], expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_evaluate_json_carries_the_recheck(tmp_path, capsys):
    path = _design_file(tmp_path, "band_max_hz = 1.0\ncutoff_factor = 1.5\nmin_participation = 1.1")
    assert main(["evaluate", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    red = data["reduction"]
    assert red["applied"] and red["modes_reduced"] == 3 and red["cutoff_hz"] == 1.5
    rows = {r["requirement"]: r for r in red["verification"]["requirements"]}
    # the full model's values are the evaluation's own
    assert rows["isolation_rz"]["full"] == data["isolation_peak"]["rz"]
