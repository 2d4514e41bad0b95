import math

from numpy.testing import assert_allclose

from vipopt.boundary import lower_threshold


def test_threshold_of_a_step():
    res = lower_threshold(lambda x: x >= 0.0123, 1e-5, 0.5, rtol=1e-6)
    assert res.status == "found"
    assert_allclose(res.value, 0.0123, rtol=2e-6)
    assert res.value >= 0.0123


def test_holds_everywhere_and_never():
    assert lower_threshold(lambda x: True, 1e-3, 1.0).status == "holds_everywhere"
    res = lower_threshold(lambda x: False, 1e-3, 1.0)
    assert res.status == "never_holds" and math.isnan(res.value)


def test_takes_the_last_switch_when_the_predicate_switches_twice():
    # true on a low island, false in the middle, true from 0.2 on: the boundary is 0.2
    pred = lambda x: (1e-4 <= x <= 1e-3) or x >= 0.2
    assert_allclose(lower_threshold(pred, 1e-5, 1.0, scan_points=25, rtol=1e-8).value, 0.2, rtol=1e-7)
