import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

from vipopt.design import paper_design
from vipopt.structure import build_model


@pytest.fixture(scope="session")
def design():
    return paper_design()


@pytest.fixture(scope="session")
def model(design):
    return build_model(design)
