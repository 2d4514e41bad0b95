"""vipopt: design-space optimisation of a passive vibration isolation platform for CMGs.

The model is the seed paper's Newton-Euler model of a cubic hexapod carrying a CMG cluster on a
satellite with flexible solar arrays (Eqs. 7-14). Typical use::

    import vipopt
    design = vipopt.load_design("studies/paper_design.toml")
    model = vipopt.build_model(design)
    G = vipopt.frequency_response(model, [1.0, 10.0, 100.0])   # (3, 6, 6) complex
    result = vipopt.evaluate(design)
    result.feasible, result.requirements
    table = vipopt.evaluate_points(design, ["strut_stiffness_n_per_m"], [[1e5], [2e5]])
    res = vipopt.simulate(design, duration_s=20.0, mounting="vip")
"""

__version__ = "0.1.0"

from .analysis import corner_frequencies, isolation_peaks, modal_frequencies, torque_deviations
from .design import (AXES, DIRECTIONS, Bus, Controller, Design, Payload, Requirements, SolarArray,
                     Struts, paper_design)
from .design_io import design_to_toml, load_design
from .errors import DesignError, SolverFailed, VipoptError
from .requirements import Evaluation, RequirementResult, evaluate
from .statespace import frequency_response
from .structure import StructuralModel, build_model
from .batch import BatchInputs, evaluate_batch
from .parameters import apply_parameters, evaluate_points, parameter_names
from .simulate import SimulationResult, simulate

__all__ = [
    "AXES", "DIRECTIONS", "Bus", "Controller", "Design", "Payload", "Requirements", "SolarArray",
    "Struts", "design_to_toml", "load_design", "paper_design", "DesignError", "SolverFailed",
    "VipoptError", "Evaluation", "RequirementResult", "evaluate", "frequency_response",
    "StructuralModel", "build_model", "corner_frequencies", "isolation_peaks",
    "modal_frequencies", "torque_deviations", "BatchInputs", "evaluate_batch", "apply_parameters",
    "evaluate_points", "parameter_names", "SimulationResult", "simulate",
]
