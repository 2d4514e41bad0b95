"""Property-based checks of the command line: mutated design and study files, and extreme but
valid parameter values, never end in a traceback, and never leave an unflagged NaN in a table."""

import re
from pathlib import Path

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vipopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
DESIGN = (ROOT / "studies" / "chosen_design.toml").read_text()
STUDY = ('[study]\nkind = "sweep"\ndesign = "design.toml"\nname = "fz"\n\n[sweep]\nbackend = "serial"\n'
         'x = { parameter = "strut_stiffness_n_per_m", min = 1.0e5, max = 2.0e5, points = 2 }\n')

BOUNDARY = ('[study]\nkind = "boundary"\ndesign = "design.toml"\nname = "fz"\n\n[boundary]\nbackend = "serial"\n'
            'scan_points = 4\nrtol = 1e-2\nalong = { parameter = "array_fundamental_hz", values = [0.5, 2.0] }\n'
            'search = { parameter = "array_damping_ratio", min = 1e-4, max = 0.1 }\nrequirement = "all"\n')

REPLACEMENTS = st.sampled_from(["-1.0", "0", "0.0", "1e300", "nan", "inf", "-inf", '"text"', "[]", "[1.0]",
                                "true", "{}", "[[1.0, 2.0]]", "1", '"sweep"', '"optimize"', '"strut_damping_n_s_per_m"'])


def _mutate(text, data):
    """Replace one value, drop a line, rename a key or break the syntax."""
    lines = text.splitlines()
    assignments = [i for i, line in enumerate(lines) if re.match(r"^\s*[\w.]+\s*=", line)]
    i = data.draw(st.sampled_from(assignments))
    how = data.draw(st.sampled_from(["value", "drop", "rename", "syntax", "inline"]))
    key, _, value = lines[i].partition("=")
    if how == "value":
        lines[i] = f"{key}= {data.draw(REPLACEMENTS)}"
    elif how == "drop":
        del lines[i]
    elif how == "rename":
        lines[i] = f"{key.strip()}_x = {value.strip()}"
    elif how == "syntax":
        lines[i] = lines[i].replace("=", "", 1)
    elif "{" in value:  # change one entry of an inline table
        entries = re.findall(r"(\w+) = ([^,}]+)", value)
        name, _ = data.draw(st.sampled_from(entries))
        lines[i] = re.sub(rf"{name} = [^,}}]+", f"{name} = {data.draw(REPLACEMENTS)}", lines[i])
    return "\n".join(lines) + "\n"


def _no_unflagged_nan(folder):
    for csv in Path(folder).glob("*.csv"):
        t = pd.read_csv(csv)
        ok = t["status"] == "ok" if "status" in t else pd.Series(True, index=t.index)
        values = t.select_dtypes("number").loc[ok]
        values = values[[c for c in values.columns if "freq" not in c and not c.endswith("_at_hz")]]
        assert not values.isna().to_numpy().any(), csv.name


def _run_cli(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    assert code in (0, 1, 2), err  # 3 would be an internal error
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return code


# 12 mutated files a run (25 before the suite's 3-minute budget); tests/test_corpus.py replays a
# fixed sample of 120 mutations every run and all 1200 with -m slow
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(data=st.data(), target=st.sampled_from(["design", "sweep", "boundary"]))
def test_mutated_files_never_traceback_and_bad_ones_write_nothing(tmp_path_factory, capsys, data, target):
    tmp = tmp_path_factory.mktemp("fz")
    design, study = DESIGN, (BOUNDARY if target == "boundary" else STUDY)
    if target == "design":
        design = _mutate(DESIGN, data)
    else:
        study = _mutate(study, data)
    (tmp / "design.toml").write_text(design)
    (tmp / "study.toml").write_text(study)
    results = tmp / "results"
    code = _run_cli(["run", str(tmp / "study.toml"), "--results-dir", str(results), "--quiet"], capsys)
    if code == 2:
        assert not results.exists() or not any(results.iterdir())
    else:
        (folder,) = [p for p in results.iterdir() if not p.name.startswith(".")]  # "name" may be mutated away
        assert any(folder.glob("*.csv"))
        _no_unflagged_nan(folder)
        # a run.json edited by hand is refused in one line by the redraw
        run = folder / "run.json"
        run.write_text(run.read_text().replace('"kind": "', '"kind": ["').replace('",\n  "vipopt_version"',
                                                                                 '"],\n  "vipopt_version"', 1))
        assert _run_cli(["plot", str(folder)], capsys) == 2
    _run_cli(["check", str(tmp / "design.toml")], capsys)


log_uniform = lambda lo, hi: st.floats(np.log10(lo), np.log10(hi)).map(lambda x: float(10.0 ** x))


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(k=log_uniform(1e2, 1e9), zeta=st.one_of(st.just(0.0), st.just(1.0), log_uniform(1e-6, 1.0)),
       f0=log_uniform(1e-3, 50.0))
def test_extreme_valid_sweep_points_give_flagged_results(tmp_path_factory, capsys, k, zeta, f0):
    tmp = tmp_path_factory.mktemp("fx")
    (tmp / "design.toml").write_text(DESIGN)
    (tmp / "study.toml").write_text(
        '[study]\nkind = "sweep"\ndesign = "design.toml"\nname = "fx"\n\n[sweep]\nbackend = "serial"\n'
        f'x = {{ parameter = "strut_stiffness_n_per_m", values = [{k!r}] }}\n'
        f'y = {{ parameter = "array_damping_ratio", values = [{zeta!r}], scale = "linear" }}\n')
    (tmp / "design.toml").write_text(re.sub(r"frequencies_hz = \[[^\]]*\]",
                                            f"frequencies_hz = [{f0!r}, {4.76 * f0!r}, {6.23 * f0!r}]", DESIGN))
    code = _run_cli(["run", str(tmp / "study.toml"), "--results-dir", str(tmp / "r"), "--quiet"], capsys)
    if code == 2:  # refused with one line (for example an array mode above the 1 kHz limit)
        return
    table = pd.read_csv(tmp / "r" / "fx" / "sweep.csv")
    assert len(table) == 1
    _no_unflagged_nan(tmp / "r" / "fx")
