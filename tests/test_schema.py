"""The TOML table reader shared by design and study files."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt import schema
from vipopt.errors import DesignError
from vipopt.schema import Field

# (kind, default, check, choices) of study options, and values to read with each
SPECS = [
    ("number", 1.0, "", ()),
    ("number", 1.0, "positive", ()),
    ("number", 0.0, "nonnegative", ()),
    ("number", 0.5, "unit_interval", ()),
    ("int", 3, "positive", ()),
    ("int", 0, "nonnegative", ()),
    ("numbers", [1.0], "positive", ()),
    ("numbers", [0.5], "unit_interval", ()),
    ("numbers", [0.0], "nonnegative", ()),
    ("string", "a", "", ()),
    ("string", "a", "", ("a", "b")),
    ("strings", ["x"], "", ()),
    ("strings", ["x"], "", ("x", "y", "z")),
    ("bool", False, "", ()),
    ("table", {}, "", ()),
]
VALUES = [1, 2.5, 0, -1, -0.5, 1.5, 3.0, 2.2, math.nan, math.inf, True, False, "a", "c", "", [], [1, 2],
          [1.0, -2.0], [0.5, 1.5], [0.25, 1.0], [1, math.nan], [1, True], ["x", "y"], ["x", "q"], ["x", 1], {}, {"k": 1},
          None, 10**20]


def _outcome(read):
    try:
        return "ok", read()
    except DesignError as exc:
        return "error", str(exc)


_TYPES = {"number": float, "int": int, "numbers": list, "string": str, "strings": list, "bool": bool, "table": dict}


def _satisfies(value, check, choices):
    items = value if isinstance(value, list) else [value]
    if choices and not all(v in choices for v in items):
        return False
    numbers = [float(v) for v in items if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if not all(math.isfinite(v) for v in numbers):
        return False
    return {"positive": all(v > 0 for v in numbers), "nonnegative": all(v >= 0 for v in numbers),
            "unit_interval": all(0 <= v <= 1 for v in numbers), "": True}[check]


@pytest.mark.parametrize("kind,default,check,choices", SPECS)
def test_option_values_are_read_or_refused_in_one_line(kind, default, check, choices):
    """Every value of every option kind either reads to a value of the kind's type that meets the
    check and the choices, or is refused with one line naming the file and the key."""
    field = Field("opt_s", kind, default, check, choices)
    accepted = 0
    for value in VALUES:
        outcome, out = _outcome(lambda v=value: schema.read_table([field], {"opt_s": v}, "s.toml", "kind"))
        if outcome == "ok":
            accepted += 1
            got = out["opt_s"]
            assert isinstance(got, _TYPES[kind]) and not (kind in ("number", "int") and isinstance(got, bool)), value
            assert _satisfies(got, check, choices), (kind, check, value, got)
        else:
            assert out.startswith("s.toml: [kind] opt_s: expected ") and "\n" not in out, out
    assert accepted >= 1
    # a default is copied, never shared between two tables
    first = schema.read_table([field], {}, "s.toml", "kind")["opt_s"]
    assert first == default and (not isinstance(default, (list, dict)) or first is not default)


def test_option_messages():
    def message(field, value):
        with pytest.raises(DesignError) as info:
            schema.read_table([field], {field.name: value}, "s.toml", "sweep")
        return str(info.value)

    assert message(Field("n", "int", 1, "positive"), 2.5) == "s.toml: [sweep] n: expected an integer, found 2.5"
    assert message(Field("f_hz", "number", 1.0, "positive"), -1) == \
        "s.toml: [sweep] f_hz: expected positive values, found -1"
    assert message(Field("z", "numbers", [0.1], "unit_interval"), [0.5, 2.0]) == \
        "s.toml: [sweep] z: expected values between 0 and 1, found [0.5, 2.0]"
    assert message(Field("backend", "string", "serial", choices=("serial", "processes")), "gpu") == \
        "s.toml: [sweep] backend: expected one of serial, processes, found 'gpu'"
    assert message(Field("quiet", "bool", False), 1) == "s.toml: [sweep] quiet: expected true or false, found 1"


def test_unknown_keys_and_tables_as_in_study_files():
    fields = [Field("a_hz", "number", 1.0), Field("b", "bool", False)]
    assert schema.read_table(fields, {}, "s.toml", "k") == {"a_hz": 1.0, "b": False}
    assert _outcome(lambda: schema.read_table(fields, [1, 2], "s.toml", "k")) == \
        ("error", "s.toml: [k]: expected a table, found [1, 2]")
    assert _outcome(lambda: schema.read_table([], {"x": 1}, "s.toml", "k")) == \
        ("error", "s.toml: [k] x: unknown key; allowed keys are (none)")
    with pytest.raises(DesignError, match=r"^s.toml: \[k\] colour: unknown key; allowed keys are a_hz, b$"):
        schema.read_table(fields, {"colour": 1}, "s.toml", "k")


def test_wrong_unit_suffix_is_named():
    fields = [Field("freq_min_hz", "number", 1.0), Field("mass_kg", "number", 1.0)]
    with pytest.raises(DesignError) as info:
        schema.read_table(fields, {"freq_min_khz": 1.0}, "s.toml", "sweep")
    assert str(info.value) == ("s.toml: [sweep] freq_min_khz: wrong unit suffix: expected 'freq_min_hz', "
                               "found 'freq_min_khz'")
    assert schema.unit_stem("stiffness_n_per_m") == "stiffness" == schema.unit_stem("stiffness_kn_per_m")


def test_no_default_leaves_a_key_out():
    fields = [Field("a", "number"), Field("b", "number", 2.0)]
    assert schema.read_table(fields, {}, None, "t") == {"b": 2.0}
    assert schema.read_table(fields, {"a": 1}, None, "t") == {"a": 1.0, "b": 2.0}


def test_vectors_matrices_and_per_item_lists():
    fields = [Field("k_n_per_m", "per_strut"), Field("p_m", "vector3"), Field("i_kg_m2", "matrix3", check="spd"),
              Field("q_m", "rows"), Field("f_hz", "list", check="positive", maximum=1e3)]
    out = schema.read_table(fields, {"k_n_per_m": 2e5, "p_m": [0, 0, 1], "i_kg_m2": np.eye(3).tolist(),
                                     "q_m": [[1, 0, 0]] * 4, "f_hz": [1, 2]}, None, "t", {"strut": 4})
    assert_allclose(out["k_n_per_m"], np.full(4, 2e5))
    assert out["p_m"].dtype == float and out["q_m"].shape == (4, 3) and out["f_hz"].tolist() == [1.0, 2.0]

    def message(data, counts=None):
        with pytest.raises(DesignError) as info:
            schema.read_table(fields, data, "d.toml", "t", counts)
        return str(info.value)

    assert message({"k_n_per_m": [1.0, 2.0]}, {"strut": 4}) == \
        "d.toml: [t] k_n_per_m: expected one value per strut (4), found shape (2,)"
    assert message({"k_n_per_m": "stiff"}, {"strut": 4}) == \
        "d.toml: [t] k_n_per_m: expected a number or one value per strut (4), found 'stiff'"
    assert message({"p_m": [0, 0]}) == "d.toml: [t] p_m: expected a list of 3 numbers, found shape (2,)"
    assert message({"p_m": [0, math.nan, 0]}) == "d.toml: [t] p_m: expected finite numbers, found [0, nan, 0]"
    assert message({"p_m": ["0", "0", "0"]}) == "d.toml: [t] p_m: expected a list of 3 numbers, found ['0', '0', '0']"
    assert "positive definite inertia matrix, found eigenvalues [-1.0, 1.0, 1.0]" in message(
        {"i_kg_m2": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]})
    assert message({"f_hz": [1, 2e3]}) == "d.toml: [t] f_hz: expected values at most 1000, found [1, 2000.0]"
    assert message({"q_m": [[1, 0], [0, 1]]}) == \
        "d.toml: [t] q_m: expected a list of [x, y, z] rows, found shape (2, 2)"


def test_a_count_may_follow_another_key():
    fields = [Field("k", "per_strut"), Field("joints_m", "rows")]
    out = schema.read_table(fields, {"k": 1.0, "joints_m": [[0, 0, 1]] * 3}, None, "t",
                            {"strut": lambda read: len(read["joints_m"])})
    assert list(out) == ["k", "joints_m"] and out["k"].shape == (3,)


def test_located_adds_the_file_and_the_array_index():
    exc = DesignError("expected positive values, found -1.0", key="[arrays] mass_kg")
    out = schema.located(exc, "d.toml", "arrays", "arrays[2]")
    assert str(out) == "d.toml: [arrays[2]] mass_kg: expected positive values, found -1.0"
    assert str(schema.located(DesignError("x", key="[bus] mass_kg"), "d.toml")) == "d.toml: [bus] mass_kg: x"
