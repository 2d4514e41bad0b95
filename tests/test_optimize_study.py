import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vipopt.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _study(tmp_path, body):
    (tmp_path / "design.toml").write_text((ROOT / "studies" / "paper_design.toml").read_text())
    p = tmp_path / "opt.toml"
    p.write_text('[study]\nkind = "optimize"\ndesign = "design.toml"\n\n' + body)
    return p


def test_optimize_study_writes_optimum_convergence_and_summary(tmp_path):
    body = ('[optimize]\nobjective = "min_array_damping"\nstarts = 1\n\n'
            "[optimize.variables.array_damping_ratio]\nlower = 0.001\nupper = 0.05\n")
    assert main(["run", str(_study(tmp_path, body)), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    out = tmp_path / "r" / "opt"
    for name in ("optimum.csv", "convergence.png", "summary.md", "requirements_comparison.csv", "optimum_design.toml",
                 "run.json"):
        assert (out / name).exists(), name
    table = pd.read_csv(out / "optimum.csv")
    assert bool(table.feasible.iloc[0]) and table.solver_status.iloc[0]
    history = pd.read_csv(out / "convergence.csv")
    assert sorted(history.start.unique()) == sorted(table.start) and np.isfinite(history.objective_scaled).all()
    # IPOPT records iteration 0 of every round as well: iterations + one per round
    assert len(history) == int(table.iterations.iloc[0]) + int(table.exchange_rounds.iloc[0]) + 1
    assert main(["plot", str(out)]) == 0  # redrawn from convergence.csv
    assert 0.012 < table.array_damping_ratio.iloc[0] < 0.018
    run = json.loads((out / "run.json").read_text())
    assert run["solver"]["starts"][0]["iterations"] > 0
    # the optimum design file is itself a valid design that passes the check
    assert main(["check", str(out / "optimum_design.toml")]) == 0


@pytest.mark.parametrize("body,fragment", [
    ('[optimize]\nobjective = "fastest"\n[optimize.variables.array_damping_ratio]\nlower = 0.001\nupper = 0.05\n',
     "[optimize] objective: expected one of"),
    ('[optimize]\n[optimize.variables.strut_colour]\nlower = 1.0\nupper = 2.0\n', "unknown design variable"),
    ('[optimize]\n[optimize.variables.strut_stiffness_n_per_m]\nlower = 1e6\nupper = 1e5\n', "expected lower < upper"),
    ('[optimize]\n[optimize.variables.strut_stiffness_n_per_m]\nlower = 1e4\nupper = 1e6\nstep = 2\n', "unknown key"),
    ('[optimize]\nobjective = "min_array_fundamental"\n[optimize.variables.strut_stiffness_n_per_m]\nlower = 1e4\nupper = 1e6\n',
     "needs the variable array_fundamental_hz"),
    ('[optimize]\nstarts = 2\n', "expected at least one table"),
    ('[optimize]\ncompare_fixed_variables = ["strut_damping_n_s_per_m"]\n'
     '[optimize.variables.strut_stiffness_n_per_m]\nlower = 1e4\nupper = 1e6\n',
     "[optimize] compare_fixed_variables: expected names of this study's variables"),
    ('[optimize]\ncompare_fixed_variables = ["strut_stiffness_n_per_m"]\n'
     '[optimize.variables.strut_stiffness_n_per_m]\nlower = 1e4\nupper = 1e6\n',
     "expected to fix some variables but not all of them"),
    ('[optimize]\n[optimize.variables."struts.upper_joint_radius_m"]\nlower = 0.4\nupper = 0.6\nscale = "linear"\n',
     "[optimize.variables.struts.upper_joint_radius_m]: a geometry variable needs the joints given by the hexapod "
     "parameters"),
])
def test_bad_optimize_study_is_one_line_exit_2(tmp_path, body, fragment):
    p = _study(tmp_path, body)
    out = subprocess.run([sys.executable, "-m", "vipopt", "run", str(p), "--results-dir", str(tmp_path / "r")],
                         capture_output=True, text=True)
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and fragment in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "r").exists()


def test_an_infeasible_codesign_writes_the_least_violating_design_under_its_own_name(tmp_path):
    # the paper design's torque_rz deviation (0.215) cannot drop to 0.1 with array damping capped at
    # 0.2 %: no start is feasible
    body = ('[optimize]\nobjective = "min_array_damping"\nstarts = 1\nspare_slots = 1\n\n'
            "[optimize.variables.array_damping_ratio]\nlower = 0.001\nupper = 0.002\n")
    assert main(["run", str(_study(tmp_path, body)), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    out = tmp_path / "r" / "opt"
    assert not (out / "optimum_design.toml").exists()
    text = (out / "least_violating_design.toml").read_text()
    assert text.startswith("# NOT feasible")
    assert main(["check", str(out / "least_violating_design.toml")]) == 1
    cmp_ = pd.read_csv(out / "requirements_comparison.csv")
    assert "least_violating_slack" in cmp_ and not cmp_.least_violating_passed.all()
    assert "least_violating_design.toml" in (out / "summary.md").read_text()


def test_compare_fixed_variables_solves_again_with_them_held(tmp_path):
    body = ('[optimize]\nobjective = "min_array_damping"\nstarts = 1\n'
            'compare_fixed_variables = ["strut_damping_n_s_per_m"]\n\n'
            "[optimize.variables.array_damping_ratio]\nlower = 0.001\nupper = 0.05\n\n"
            "[optimize.variables.strut_damping_n_s_per_m]\nlower = 200.0\nupper = 2000.0\n")
    assert main(["run", str(_study(tmp_path, body)), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    out = tmp_path / "r" / "opt"
    free, fixed = pd.read_csv(out / "optimum.csv"), pd.read_csv(out / "optimum_fixed_variables.csv")
    assert "strut_damping_n_s_per_m" not in fixed.columns and bool(fixed.feasible.iloc[0])
    # freeing a variable cannot make the optimum worse (both from the same start)
    assert free.objective.iloc[0] <= fixed.objective.iloc[0] * (1 + 1e-6)
    run = json.loads((out / "run.json").read_text())
    assert run["fixed_variables"] == ["strut_damping_n_s_per_m"]
    assert run["fixed_variables_objective"] == pytest.approx(fixed.objective.iloc[0])
    assert "held at the base design's values" in (out / "summary.md").read_text()
