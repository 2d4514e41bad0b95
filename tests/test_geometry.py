import math

import numpy as np
from numpy.testing import assert_allclose

from vipopt.design import Struts
from vipopt.geometry import skew, strut_directions, strut_lengths_m


def test_cubic_configuration_sum_of_dyads_is_twice_identity():
    # docs/model.md, "Strut geometry": a cubic hexapod has sum s_i s_i^T = 2 E_3
    s = strut_directions(Struts())
    assert_allclose(s.T @ s, 2 * np.eye(3), atol=1e-14)


def test_cubic_struts_orthogonal_in_pairs_and_length():
    s = strut_directions(Struts())
    gram = np.abs(s @ s.T)
    # each strut is orthogonal to four others and parallel to one (the opposite cube edge)
    for i in range(6):
        assert np.sum(gram[i] < 1e-12) == 4
    # strut length R sqrt(3/2) for R = 0.5 m (docs/model.md, "Strut geometry")
    assert_allclose(strut_lengths_m(Struts()), 0.5 * math.sqrt(1.5), rtol=1e-14)


def test_non_cubic_height_breaks_the_identity():
    import dataclasses

    s = strut_directions(dataclasses.replace(Struts(), joint_plane_separation_m=0.5))
    assert not np.allclose(s.T @ s, 2 * np.eye(3), atol=1e-3)


def test_skew_is_cross_product():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=3), rng.normal(size=3)
    assert_allclose(skew(a) @ b, np.cross(a, b))
