import json
from pathlib import Path

import pandas as pd
from numpy.testing import assert_allclose

from vipopt.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _small_study(tmp_path):
    (tmp_path / "design.toml").write_text((ROOT / "studies" / "paper_design.toml").read_text())
    p = tmp_path / "loop.toml"
    p.write_text('[study]\nkind = "attitude_loop"\ndesign = "design.toml"\n\n[attitude_loop]\n'
                 "fig6_points = 5\nthreshold_fundamentals_hz = [1.02]\nmap_points = 3\nboundary_fundamentals = 2\n")
    return p


def test_attitude_study_writes_table1_fig6_thresholds_and_map(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VIPOPT_PROGRESS_SECONDS", "0")  # progress lines at every tenth (stderr is no terminal)
    assert main(["run", str(_small_study(tmp_path)), "--results-dir", str(tmp_path / "r")]) == 0
    # the progress in a log: plain lines, no escape codes; the long steps (thresholds, boundary
    # curve, map, sensitivity) report their own searches and points inside the 7 steps
    err = capsys.readouterr().err
    assert "\x1b[" not in err and "\r" not in err
    lines = err.splitlines()
    assert "attitude study 4/7 > damping thresholds: 6/6 searches (100 %)" in err
    assert any(x.startswith("attitude study 5/7 > boundary curve: ") and "/12 searches (" in x for x in lines)
    assert any(x.startswith("attitude study 5/7 > feasibility map: ") and "/9 points (" in x for x in lines)
    assert any(x.startswith("attitude study 6/7 > threshold sensitivity: ") for x in lines)
    assert lines[-1].startswith("attitude study: 7/7 steps (100 %), done in ")
    out = tmp_path / "r" / "loop"
    for name in ("table1_margins.csv", "fig6_gain_margin_vs_array_damping.csv", "fig6_gain_margin_vs_array_damping.png",
                 "damping_thresholds.csv", "feasibility_map.csv", "feasibility_map.png", "summary.md",
                 "python_control_comparison.csv"):
        assert (out / name).exists(), name
    t1 = pd.read_csv(out / "table1_margins.csv")
    assert set(t1.loop_model) == {"cascade", "coupled"} and set(t1.axis) == {"x", "y", "z"}
    # Table 1, z axis, cascade: 23.7 dB in the paper; our reading lands within 0.5 dB
    z = t1[(t1.loop_model == "cascade") & (t1.axis == "z")].iloc[0]
    assert_allclose(z.gain_margin_db, 23.7, atol=0.5)
    th = pd.read_csv(out / "damping_thresholds.csv")
    cascade = th[th.loop_model == "cascade"].iloc[0]
    # Fig. 6: unstable below ~0.1 %, satisfactory (GM >= 6 dB) above ~0.15 %
    assert 0.0005 < cascade.min_damping_for_stability < 0.0015
    assert cascade.min_damping_for_stability < cascade.min_damping_for_gain_margin < 0.002


def test_bisected_threshold_is_a_real_stability_boundary():
    from vipopt.boundary import lower_threshold
    from vipopt.design import paper_design
    from vipopt.margins import AttitudeLoop

    d = paper_design()
    stable = lambda z: AttitudeLoop(d.with_arrays(damping_ratio=z), loop_model="cascade").is_stable()
    res = lower_threshold(stable, 1e-5, 0.5, rtol=1e-6)
    assert stable(res.value) and not stable(res.value * (1 - 1e-5))


def test_batched_thresholds_are_the_single_path_searches():
    """The attitude study's thresholds come from one batched scan and bisection of every search
    (vipopt.studies.attitude_loop._lower_thresholds); each equals the single-design search,
    step for step (vipopt.boundary.lower_threshold with the single path's predicates)."""
    from vipopt.boundary import lower_threshold
    from vipopt.design import paper_design
    from vipopt.studies import attitude_loop as A

    d = paper_design()
    families = [(1.02, "cascade"), (0.05, "coupled")]
    found, brackets = A._lower_thresholds(A._BatchedPredicates(d), families, 1e-5, 0.5)
    for fam in families:
        p = A._Predicates(d, *fam)
        for name, single in (("stable", p.stable), ("gain_margin", p.gain_margin_ok)):
            ref = lower_threshold(single, 1e-5, 0.5)
            th = found[fam, name]
            assert (th.status, th.evaluations) == (ref.status, ref.evaluations), (fam, name)
            assert_allclose(th.value, ref.value, rtol=1e-12)
            if th.status == "found":
                a, b = brackets[fam, name]
                assert b == th.value and single(b) and not single(a)
    # the cascade at 1.02 Hz has both thresholds inside the range (Fig. 6), the coupled loop at
    # 0.05 Hz is stable over the whole range: both kinds of result are compared
    assert found[families[0], "stable"].status == "found"
    assert found[families[1], "stable"].status == "holds_everywhere"


def test_evaluate_json_has_margins_and_stability(capsys):
    assert main(["evaluate", str(ROOT / "studies" / "paper_design.toml"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["margins"]) == {"x", "y", "z"}
    for axis in "xyz":
        assert set(data["margins"][axis]) == {"gain_margin_db", "phase_margin_deg", "gain_crossover_hz",
                                              "phase_crossover_hz", "bandwidth_hz"}
    assert data["closed_loop_stable"] is True


def test_infinite_gain_margin_is_null_in_json():
    import math

    from vipopt.margins import AxisMargins

    m = AxisMargins(math.inf, 70.0, 0.4, math.nan, 0.5, math.inf, (), (0.4,))
    data = json.loads(json.dumps(m.to_json_dict(), allow_nan=False))
    assert data["gain_margin_db"] is None and data["phase_crossover_hz"] is None
    assert data["phase_margin_deg"] == 70.0


def test_bad_gains_are_refused(tmp_path):
    import subprocess
    import sys

    text = (ROOT / "studies" / "paper_design.toml").read_text()
    for bad, fragment in (("proportional_gain_n_m_per_rad = [2000.0, 2000.0, 2000.0]",
                           "proportional_gain_n_m_per_rad = [-2000.0, 2000.0, 2000.0]"),
                          ("integral_gain_n_m_per_rad_s = [0.1, 0.1, 0.1]", "integral_gain_n_m_per_rad_s = inf")):
        p = tmp_path / "g.toml"
        p.write_text(text.replace(bad, fragment))
        out = subprocess.run([sys.executable, "-m", "vipopt", "evaluate", str(p)], capture_output=True, text=True)
        assert out.returncode == 2 and "[controller]" in out.stderr and "Traceback" not in out.stderr
