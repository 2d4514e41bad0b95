"""Property-based checks: extreme but valid designs give a result, never a crash or a NaN."""

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vipopt.design import paper_design
from vipopt.errors import DesignError
from vipopt.studies.report import jsonable as _jsonable
from vipopt.requirements import evaluate

log_uniform = lambda lo, hi: st.floats(np.log10(lo), np.log10(hi)).map(lambda x: 10.0 ** x)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(k=log_uniform(1e2, 1e9), c=st.one_of(st.just(0.0), log_uniform(1e-1, 1e5)),
       f0=log_uniform(1e-3, 50.0), zeta=st.one_of(st.just(0.0), st.just(1.0), log_uniform(1e-5, 1.0)),
       loop=st.sampled_from(["coupled", "cascade"]))
def test_extreme_designs_evaluate_without_crash_or_nan(k, c, f0, zeta, loop):
    import dataclasses

    d = paper_design().with_struts(k, c).with_arrays(fundamental_hz=f0, damping_ratio=zeta)
    d = d.replace(controller=dataclasses.replace(d.controller, loop_model=loop))
    try:
        ev = evaluate(d)
    except DesignError:
        return  # refused with a message: acceptable for input the model cannot represent
    text = json.dumps(_jsonable(ev.to_json_dict()), allow_nan=False)
    assert "NaN" not in text
    for r in ev.requirements:
        assert not np.isnan(r.value), r.name
