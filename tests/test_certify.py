import math
import subprocess
import sys
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from vipopt.certify import certify_band, certify_design
from vipopt.design import paper_design

ROOT = Path(__file__).resolve().parents[1]


def test_certificate_is_tight_and_never_below_the_exact_peak():
    for c in certify_design(paper_design()):
        assert c.certified_bound >= c.exact_peak * (1 - 1e-9), c
        assert c.certified_bound <= c.exact_peak * (1 + 1e-4), c
        assert c.proves_requirement and c.solve_time_s < 60


def test_single_mode_above_the_band_edge_is_analytic():
    # G = w^2 / (s^2 + 2 z w s + w^2) with w = 3 w_h: the band contains the resonance, whose
    # peak is 1 / (2 z sqrt(1 - z^2))
    wh, z = 2 * math.pi * 100.0, 0.05
    w = 3 * wh
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[w * w, 0.0]])
    gamma, status = certify_band(A, B, C, wh, scale=10.0)
    assert_allclose(gamma, 1 / (2 * z * math.sqrt(1 - z * z)), rtol=1e-4)
    # and a mode below the band edge is certified at its value at the edge
    w = 0.5 * wh
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    C = np.array([[w * w, 0.0]])
    gamma, status = certify_band(A, B, C, wh, scale=0.3)
    edge = abs(w * w / ((1j * wh) ** 2 + 2j * z * w * wh + w * w))
    assert_allclose(gamma, edge, rtol=1e-4)
    assert gamma >= edge * (1 - 1e-9)


def test_stiff_struts_are_not_certified(tmp_path):
    text = (ROOT / "studies" / "paper_design.toml").read_text()
    text = text.replace("stiffness_n_per_m = [150000.0, 150000.0, 150000.0, 150000.0, 150000.0, 150000.0]",
                        "stiffness_n_per_m = 3000000.0")
    p = tmp_path / "stiff.toml"
    p.write_text(text)
    out = subprocess.run([sys.executable, "-m", "vipopt", "certify", str(p), "--direction", "rz"],
                         capture_output=True, text=True)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "NOT proved" in out.stdout
