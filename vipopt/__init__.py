"""vipopt: design-space optimisation of a passive vibration isolation platform for CMGs.

The model is the seed paper's Newton-Euler model of a cubic hexapod carrying a CMG cluster on a
satellite with flexible solar arrays (Eqs. 7-14). Typical use::

    import vipopt
    design = vipopt.load_design("studies/paper_design.toml")
    model = vipopt.build_model(design)
    G = vipopt.frequency_response(model, [1.0, 10.0, 100.0])   # (3, 6, 6) complex
    result = vipopt.evaluate(design)
    result.feasible, result.requirements, result.frame()
    table = vipopt.evaluate_points(design, ["strut_stiffness_n_per_m"], [[1e5], [2e5]])
    problem = vipopt.CoDesignProblem(design, [vipopt.DesignVariable("strut_stiffness_n_per_m", 2e4, 1e6)])
    best = problem.solve()
    res = vipopt.simulate(design, duration_s=20.0, mounting="vip")
    study = vipopt.load_study("studies/sweep_strut_stiffness.toml"); vipopt.run_study(study, "results")

The layers: the model (:mod:`~vipopt.design`, :mod:`~vipopt.structure`, :mod:`~vipopt.statespace`,
...), the analyses (:mod:`~vipopt.analysis`, :mod:`~vipopt.margins`, :mod:`~vipopt.requirements`,
:mod:`~vipopt.certify`), the engines over many designs (:mod:`~vipopt.batch`,
:mod:`~vipopt.parameters`, :mod:`~vipopt.optimize`, :mod:`~vipopt.pareto`, :mod:`~vipopt.simulate`)
and the study kinds (:mod:`vipopt.studies`).
"""

from importlib.metadata import PackageNotFoundError as _NotInstalled, version as _version

try:
    __version__ = _version("vipopt")
except _NotInstalled:  # an uninstalled source tree
    __version__ = "unknown"

from .analysis import corner_frequencies, isolation_peaks, modal_frequencies, torque_deviations
from .batch import BatchInputs, BatchResult, evaluate_batch
from .certify import Certificate, certify_design
from .design import (AXES, DIRECTIONS, Bus, CmgCluster, Controller, Design, Payload, Requirements, SolarArray,
                     Struts, paper_design)
from .design_io import design_to_toml, load_design
from .errors import DesignError, VipoptError
from .margins import AttitudeLoop, AxisMargins, stability_margins
from .optimize import OBJECTIVES, VARIABLES, CoDesignProblem, DesignVariable, OptimizationResult
from .parameters import apply_parameters, evaluate_points, parameter_names
from .requirements import GROUPS, Evaluation, Requirement, RequirementResult, evaluate, requirement_set
from .simulate import SimulationResult, simulate
from .statespace import frequency_response
from .structure import StructuralModel, build_model
from .studies.spec import Study, load_study, run_study

__all__ = [
    "AXES", "DIRECTIONS", "Bus", "CmgCluster", "Controller", "Design", "Payload", "Requirements", "SolarArray",
    "Struts", "design_to_toml", "load_design", "paper_design", "DesignError", "VipoptError",
    "GROUPS", "Requirement", "requirement_set", "Evaluation", "RequirementResult", "evaluate",
    "frequency_response", "StructuralModel", "build_model", "corner_frequencies", "isolation_peaks",
    "modal_frequencies", "torque_deviations", "AttitudeLoop", "AxisMargins", "stability_margins", "Certificate", "certify_design",
    "BatchInputs", "BatchResult", "evaluate_batch", "apply_parameters", "evaluate_points", "parameter_names",
    "OBJECTIVES", "VARIABLES", "CoDesignProblem", "DesignVariable", "OptimizationResult",
    "SimulationResult", "simulate", "Study", "load_study", "run_study",
]
