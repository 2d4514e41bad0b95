"""What a run tells its user (issue 13): the verdict line per study, --fail-on-infeasible, the
limiting requirement, the frequency each value is set at, and the diagnoses of requirements no
design variable can fix."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import vipopt
from vipopt.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _study(tmp_path, kind, options, design="paper_design.toml", name="s"):
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[study]\nkind = "{kind}"\ndesign = "{ROOT / "studies" / design}"\nname = "{name}"\n\n'
                    f"[{kind}]\n{options}\n")
    return path


def test_run_prints_one_verdict_line_per_study_and_fail_on_infeasible_exits_1(tmp_path, capsys):
    evaluate = _study(tmp_path, "evaluate", "points = 20", name="ev")
    sweep = _study(tmp_path, "sweep", 'backend = "serial"\nx = { parameter = "strut_stiffness_n_per_m", min = 2.0e4, '
                   "max = 2.0e6, points = 5 }", "chosen_design.toml", name="sw")
    assert main(["run", str(evaluate), str(sweep), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == (f"ev: design NOT feasible, fails torque_deviation_rz; limiting: torque_deviation_rz; "
                      f"wrote {tmp_path / 'r' / 'ev'}/")
    n_ok = int(__import__("pandas").read_csv(tmp_path / "r" / "sw" / "sweep.csv")["feasible"].sum())
    assert out[1].startswith(f"sw: {n_ok} of 5 points feasible; wrote ")
    # the paper design fails torque_deviation_rz: with the flag the run says so and exits 1
    assert main(["run", str(evaluate), "--results-dir", str(tmp_path / "r"), "--quiet", "--fail-on-infeasible"]) == 1
    err = capsys.readouterr().err
    assert err == "vipopt: no feasible design in ev (--fail-on-infeasible)\n"
    chosen = _study(tmp_path, "evaluate", "points = 20", "chosen_design.toml", name="ok")
    assert main(["run", str(chosen), "--results-dir", str(tmp_path / "r"), "--quiet", "--fail-on-infeasible"]) == 0
    run = json.loads((tmp_path / "r" / "ok" / "run.json").read_text())
    assert run["verdict"]["feasible"] is True and run["verdict"]["text"].startswith("design feasible; limiting: ")


def test_json_names_the_limiting_requirement_and_where_each_value_is_set(capsys):
    assert main(["evaluate", str(ROOT / "studies" / "paper_design.toml"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    rows = {r["name"]: r for r in data["requirements"]}
    assert rows["torque_deviation_rz"]["at_hz"] == pytest.approx(1.2219, abs=1e-3)  # the array mode
    assert rows["isolation_x"]["at_hz"] == 100.0 and rows["isolation_x"]["unit"] == "1"
    assert rows["gain_margin_y"]["unit"] == "dB"
    # the smallest slack relative to its limit: rz fails by 0.115 of 0.1
    relative = {n: r["slack"] / abs(r["upper"] if r["upper"] is not None else r["lower"])
                for n, r in rows.items() if n != "closed_loop_spectral_abscissa"}
    assert data["limiting_requirement"] == min(relative, key=relative.get) == "torque_deviation_rz"


def _heavy_payload(factor):
    d = vipopt.paper_design()
    return d.replace(payload=dataclasses.replace(d.payload, mass_kg=d.payload.mass_kg * factor))


def test_a_torque_requirement_set_at_0_hz_is_diagnosed_and_no_strut_or_array_setting_moves_it():
    ev = vipopt.evaluate(_heavy_payload(3.0))
    rx = {r.name: r for r in ev.requirements}["torque_deviation_rx"]
    assert not rx.passed
    notes = [d for d in ev.diagnoses if d.startswith("torque_deviation_rx")]
    assert len(notes) == 1 and "set at 0 Hz" in notes[0] and "248.4 kg" in notes[0]
    # the claim the note makes: the value is the same whatever the struts and arrays
    for k, c, f0, zeta in [(2e4, 50.0, 0.3, 0.02), (2e6, 5e3, 3.0, 0.001)]:
        d = _heavy_payload(3.0).with_struts(k, c).with_arrays(fundamental_hz=f0, damping_ratio=zeta)
        G0 = vipopt.frequency_response(vipopt.build_model(d), [0.0])[0]
        assert abs(abs(G0[3, 3]) - 1) == pytest.approx(rx.value, rel=1e-9)
    # a requirement set by an array mode (the paper's rz at 1.22 Hz) is not diagnosed so
    assert not any(d.startswith("torque_deviation_rz") for d in vipopt.evaluate(vipopt.paper_design()).diagnoses)


def test_an_unstable_loop_names_its_axis_and_pole_and_the_paper_gains():
    d = vipopt.paper_design()
    # the user: a 500 kg bus, two arrays at 0.4 Hz, 80 kN/m and 300 N s/m struts, the paper's gains
    d = d.replace(bus=dataclasses.replace(d.bus, mass_kg=500.0, inertia_kg_m2=d.bus.inertia_kg_m2 * 500 / 1120.75),
                  arrays=d.arrays[:2]).with_struts(8e4, 300.0).with_arrays(fundamental_hz=0.4)
    ev = vipopt.evaluate(d)
    assert not ev.closed_loop_stable
    note = next(x for x in ev.diagnoses if x.startswith("the closed loop is unstable"))
    assert "the controller gains are the paper's defaults" in note
    lam = vipopt.AttitudeLoop(d).closed_loop_eigenvalues()
    worst = lam[np.argmax(lam.real)]
    assert f"pole {worst.real:.4g}" in note
    # with other gains the note leaves the paper out
    c = dataclasses.replace(d.controller, proportional_gain_n_m_per_rad=np.full(3, 2100.0))
    ev2 = vipopt.evaluate(d.replace(controller=c))
    assert all("paper's defaults" not in x for x in ev2.diagnoses)


def test_a_slow_stable_pole_is_remarked_on():
    ev = vipopt.evaluate(vipopt.paper_design())
    a = {r.name: r.value for r in ev.requirements}["closed_loop_spectral_abscissa"]
    assert -1e-3 < a < 0
    assert any(f"time constant of {-1 / a / 3600:.2g} h" in x for x in ev.diagnoses)


def test_python_api_errors_are_design_errors_with_a_suggestion():
    d = vipopt.paper_design()
    with pytest.raises(vipopt.DesignError, match=r"found 'array_damping' \(did you mean 'array_damping_ratio'\?\)"):
        vipopt.evaluate_points(d, ["array_damping"], [[0.01]])  # was ValueError: not enough values to unpack
    with pytest.raises(vipopt.DesignError, match=r"did you mean 'payload.mass_kg'"):
        vipopt.apply_parameters(d, {"payload.masss_kg": 80.0})  # was AttributeError
    with pytest.raises(vipopt.DesignError, match=r"expected points of shape \(n, 1\)"):
        vipopt.evaluate_points(d, ["payload.mass_kg"], [[80.0, 1.0]])
    # a design-file alias is the batch parameter it names
    assert np.all(vipopt.apply_parameters(d, {"struts.stiffness_n_per_m": 1e5}).struts.stiffness_n_per_m == 1e5)


def _arrays_text(frequencies="[0.4]", kinds=True, placed=True, count=2):
    text = (ROOT / "studies" / "paper_design.toml").read_text()
    head, *arrays = text.split("[[arrays]]")
    tail = arrays[-1][arrays[-1].index("[controller]"):]
    one = arrays[0][:arrays[0].index("[controller]")] if "[controller]" in arrays[0] else arrays[0]
    import re

    one = re.sub(r"frequencies_hz = .*\n", f"frequencies_hz = {frequencies}\n", one)
    one = re.sub(r"damping_ratio = .*\n", "damping_ratio = 0.01\n", one)
    if not kinds:
        one = re.sub(r"mode_kinds = .*\n", "", one)
    if not placed:
        one = re.sub(r"position_m = .*\n", "", one)
        one = re.sub(r"rotation = \[\n(.*\n){3}\]\n", "", one)
    return head + "".join("[[arrays]]" + one for _ in range(count)) + tail


def test_mode_kinds_default_for_any_number_of_modes(tmp_path):
    """frequencies_hz = [0.4] without mode_kinds failed with 'expected one kind per mode (1) ... found nothing'."""
    path = tmp_path / "d.toml"
    path.write_text(_arrays_text("[0.4, 1.1, 2.5, 3.3, 5.0]", kinds=False))
    d = vipopt.load_design(path)
    assert d.arrays[0].mode_kinds == ("bending", "torsion", "bending", "torsion", "bending")
    assert vipopt.default_mode_kinds(3) == vipopt.paper_design().arrays[0].mode_kinds
    assert vipopt.SolarArray(frequencies_hz=[0.4], damping_ratio=[0.01]).mode_kinds == ("bending",)


def test_arrays_without_a_place_are_refused_unless_they_are_the_papers_three(tmp_path, capsys):
    """Two [[arrays]] without position_m and rotation took the paper's first two slots (90 and 210 deg)."""
    path = tmp_path / "d.toml"
    path.write_text(_arrays_text(kinds=False, placed=False, count=2))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[arrays[0]] position_m: expected position_m and rotation for each array" in err
    path.write_text(_arrays_text(kinds=False, placed=False, count=3))  # the paper's layout: its slots are the defaults
    assert [tuple(a.position_m) for a in vipopt.load_design(path).arrays] == \
        [tuple(a.position_m) for a in vipopt.paper_design().arrays]


def test_version_kinds_and_per_command_examples(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0 and capsys.readouterr().out == f"vipopt {vipopt.__version__}\n"
    assert main(["kinds"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(vipopt.studies.KINDS)
    assert main(["kinds", "montecarlo"]) == 0
    text = capsys.readouterr().out
    for f in vipopt.studies.KINDS["montecarlo"].options:
        assert f"  {f.name} " in text and f.doc in text, f.name
    assert "samples" in text and "at most 1,000,000" in text
    assert main(["kinds", "nope"]) == 2 and "expected a study kind" in capsys.readouterr().err
    for command in ("run", "check", "kinds", "show"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert f"vipopt {command} " in capsys.readouterr().out.split("examples:")[1]


def test_readme_option_tables_are_the_generated_ones():
    from vipopt.studies.reference import markdown_reference

    text = (ROOT / "README.md").read_text()
    inside = text.split("<!-- options:begin -->\n")[1].split("<!-- options:end -->")[0]
    assert inside == markdown_reference(), "run: vipopt kinds --markdown, and paste it between the markers"
    assert all(f.doc for k in vipopt.studies.KINDS.values() for f in k.options)


def test_show_writes_every_default_as_toml_that_loads_back_to_the_same_design(tmp_path, capsys):
    assert main(["show", str(ROOT / "studies" / "chosen_design.toml")]) == 0
    first = capsys.readouterr().out
    (tmp_path / "shown.toml").write_text(first)
    assert main(["show", str(tmp_path / "shown.toml")]) == 0
    second = capsys.readouterr().out
    assert first.split("\n", 1)[1] == second.split("\n", 1)[1]  # all but the header line
    a, b = vipopt.load_design(ROOT / "studies" / "chosen_design.toml"), vipopt.load_design(tmp_path / "shown.toml")
    assert vipopt.design_to_toml(a) == vipopt.design_to_toml(b)
    assert vipopt.evaluate(a).values() == vipopt.evaluate(b).values()
    # a minimal file: the defaults are written out, [cmg] included
    assert "[cmg]" in first and "mode_kinds" in first


def test_init_writes_a_design_and_a_study_of_every_kind_that_load_and_run(tmp_path, capsys):
    folder = tmp_path / "mine"
    assert main(["init", str(folder)]) == 0
    assert sorted(p.stem for p in folder.glob("*.toml")) == sorted(["design", *vipopt.studies.KINDS])
    for kind in vipopt.studies.KINDS:
        study = vipopt.load_study(folder / f"{kind}.toml")  # every starter study is valid as written
        assert study.kind == kind
    text = (folder / "sweep.toml").read_text().replace('points = 21 }', 'points = 3 }\nbackend = "serial"')
    (folder / "sweep.toml").write_text(text)
    capsys.readouterr()
    assert main(["run", str(folder / "evaluate.toml"), str(folder / "sweep.toml"), "--results-dir",
                 str(tmp_path / "r"), "--quiet"]) == 0
    assert (tmp_path / "r" / "sweep" / "sweep.csv").exists()
    # a second init into the same folder writes nothing
    before = {p: p.read_text() for p in folder.glob("*.toml")}
    assert main(["init", str(folder)]) == 2
    assert {p: p.read_text() for p in folder.glob("*.toml")} == before


def test_modes_are_labelled_array_or_platform_and_an_unstable_loop_reads_the_same_everywhere(tmp_path, capsys):
    from vipopt.analysis import mode_labels

    d = vipopt.paper_design()
    labels, share = mode_labels(vipopt.build_model(d))
    assert labels == ["array"] * 9 + ["platform"] * 6  # three arrays of three modes, six strut modes
    rigid = vipopt.build_model(d.without_array_flexibility())
    assert mode_labels(rigid)[0] == ["platform"] * 6 and np.all(mode_labels(rigid)[1] == 0)
    # the unstable user design: GM is -inf in the margins table and in the requirement rows
    unstable = d.replace(bus=dataclasses.replace(d.bus, mass_kg=500.0, inertia_kg_m2=d.bus.inertia_kg_m2 * 500 / 1120.75),
                         arrays=d.arrays[:2]).with_struts(8e4, 300.0).with_arrays(fundamental_hz=0.4)
    (tmp_path / "u.toml").write_text(vipopt.design_to_toml(unstable))
    assert main(["evaluate", str(tmp_path / "u.toml")]) == 0
    out = capsys.readouterr().out
    margins = out.split("bandwidth (Hz)\n")[1].split("\n\n")[0].splitlines()
    assert [line.split()[1] for line in margins] == ["-inf"] * 3
    rows = [line for line in out.splitlines() if line.startswith("gain_margin_")]
    assert all(line.split()[1] == "-inf" and line.endswith("FAIL") for line in rows)


def test_sweep_tables_carry_the_frequency_each_value_is_set_at_equal_on_both_paths():
    d = vipopt.paper_design()
    points = [[5e4], [1.5e5], [6e5]]
    table = vipopt.evaluate_points(d, ["strut_stiffness_n_per_m"], points, backend="serial")
    names = [r.name for r in vipopt.requirement_set(d.requirements) if r.group != "stability"]
    assert [f"{n}_at_hz" for n in names] == [c for c in table.columns if c.endswith("_at_hz")]
    for row, (k,) in zip(table.itertuples(), points):
        single = vipopt.evaluate(d.with_struts(k, None)).frequencies()
        for n in names:
            a, b = getattr(row, f"{n}_at_hz"), single[f"{n}_at_hz"]
            assert (np.isnan(a) and np.isnan(b)) or a == pytest.approx(b, rel=1e-6, abs=1e-9), (k, n, a, b)
