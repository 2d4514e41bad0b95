"""Design variables of the co-design kinds (``optimize``, ``pareto``), read from study files::

    [optimize.variables.strut_stiffness_n_per_m]
    lower = 2e4
    upper = 1e6
    scale = "log"                          # or "linear"
    per_strut = false

    [optimize.variables."controller.derivative_gain_n_m_s_per_rad"]
    lower = 1e3
    upper = 1e4
    per_axis = true                        # one gain per axis x, y, z (default: shared)

    [optimize.variables."struts.joint_plane_separation_m"]
    lower = 0.25
    upper = 0.5
    scale = "linear"

A controller variable's name is its ``[controller]`` key, a geometry variable's its ``[struts]``
key (:data:`vipopt.optimize.GEOMETRY_VARIABLES`), quoted in the table header. The hexapod
parameters as variables need a design that gives its joints by them.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import DesignError
from ..optimize import CONTROLLER_VARIABLES, OBJECTIVES, VARIABLES, DesignVariable, check_geometry_variables
from ..parameters import validate_value

__all__ = ["variables_from_table", "check_codesign_design", "parse_codesign_options"]

_VAR_KEYS = ("lower", "upper", "scale", "per_strut", "per_axis")


def variables_from_table(table, source, section):
    """DesignVariable objects from ``[<section>.variables.<name>]`` tables, validated."""
    if not table:
        raise DesignError(f"expected at least one table [{section}.variables.<name>] with <name> from "
                          f"{', '.join(VARIABLES)}", source, f"[{section}] variables")
    out = []
    for name, spec in table.items():
        key = f"[{section}.variables.{name}]"
        if name not in VARIABLES:
            raise DesignError(f"unknown design variable; expected one of {', '.join(VARIABLES)}", source, key)
        if not isinstance(spec, dict):
            raise DesignError(f"expected a table with {', '.join(_VAR_KEYS)}, found {spec!r}", source, key)
        for k in spec:
            if k not in _VAR_KEYS:
                raise DesignError(f"unknown key; allowed keys are {', '.join(_VAR_KEYS)}", source, f"{key} {k}")
        for k in ("lower", "upper"):
            v = spec.get(k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DesignError(f"expected a finite number, found {v!r}", source, f"{key} {k}")
        lo, hi = float(spec["lower"]), float(spec["upper"])
        if not lo < hi:
            raise DesignError(f"expected lower < upper, found {lo!r} >= {hi!r}", source, f"{key} upper")
        scale = spec.get("scale", "log")
        if scale not in ("log", "linear"):
            raise DesignError(f"expected 'log' or 'linear', found {scale!r}", source, f"{key} scale")
        if scale == "log" and lo <= 0:
            raise DesignError(f"expected a positive lower bound on a log scale, found {lo!r}", source, f"{key} lower")
        if name == "array_damping_ratio" and not (0 <= lo and hi <= 1):
            raise DesignError(f"expected bounds within [0, 1], found [{lo!r}, {hi!r}]", source, f"{key} lower")
        per = spec.get("per_strut", False)
        if not isinstance(per, bool) or (per and not name.startswith("strut_")):
            raise DesignError(f"expected true or false (true only for strut variables), found {per!r}",
                              source, f"{key} per_strut")
        per_axis = spec.get("per_axis", False)
        if not isinstance(per_axis, bool) or (per_axis and name not in CONTROLLER_VARIABLES[:3]):
            raise DesignError(f"expected true or false (true only for controller gains), found {per_axis!r}",
                              source, f"{key} per_axis")
        out.append(DesignVariable(name, lo, hi, scale, per, per_axis))
    return out


def check_codesign_design(design, variables, source, section):
    """Refuse a base design or variable bounds that the co-design model cannot represent.

    The symbolic model gives every array mode one damping ratio, so the base design's arrays
    must share one; the bounds must be values the design file accepts.
    """
    if design.arrays:
        zetas = np.concatenate([np.asarray(a.damping_ratio, float) for a in design.arrays])
        if not np.all(zetas == zetas[0]):
            raise DesignError(f"expected one damping ratio for every array mode (the co-design model varies one), "
                              f"found {sorted(set(zetas.tolist()))}", source, f"[{section}]")
    elif any(v.name.startswith("array_") for v in variables):
        raise DesignError("the design has no arrays to vary", source, f"[{section}.variables]")
    check_geometry_variables(design, variables, source, f"[{section}.variables.{{name}}]")
    for v in variables:
        if v.name == "strut_series_stiffness_n_per_m" and len(design.struts.relaxing) != design.struts.count:
            raise DesignError("expected a design with three-parameter struts ([struts] model = \"three_parameter\", "
                              "a finite series_stiffness_n_per_m on every strut) for this variable, found model = "
                              f"{design.struts.model!r}", source, f"[{section}.variables.{v.name}]")
        for bound in ("lower", "upper"):
            validate_value(design, v.name, getattr(v, bound), source, f"[{section}.variables.{v.name}] {bound}")


def parse_codesign_options(options, design, source, section):
    """The options of an ``optimize`` or ``pareto`` table with ``variables`` parsed into
    :class:`~vipopt.optimize.DesignVariable` objects, checked against the design and objective."""
    variables = variables_from_table(options["variables"], source, section)
    check_codesign_design(design, variables, source, section)
    names = [v.name for v in variables]
    objective = OBJECTIVES[options["objective"]]
    need = objective.quantity if objective.quantity in VARIABLES else None
    if need and need not in names:
        raise DesignError(f"objective {options['objective']!r} needs the variable {need}, found {', '.join(names)}",
                          source, f"[{section}] objective")
    return {**options, "variables": variables}
