import numpy as np
import pandas as pd
import pytest
from pandas.testing import assert_frame_equal

from vipopt.design import paper_design
from vipopt.studies.montecarlo import run_montecarlo, sample_inputs


@pytest.fixture(scope="module")
def inputs():
    return sample_inputs(paper_design(), 40, seed=3)


def test_samples_stay_physical(inputs):
    assert np.all(np.linalg.eigvalsh(inputs.bus_inertia_kg_m2) > 0)
    assert np.all(inputs.array_damping_ratio > 0) and np.all(inputs.stiffness_n_per_m > 0)


def test_serial_and_process_backends_agree_exactly(inputs):
    serial = run_montecarlo(paper_design(), inputs, "serial", chunk=16)
    procs = run_montecarlo(paper_design(), inputs, "processes", chunk=16, workers=2)
    assert_frame_equal(serial, procs)
    assert len(serial) == 40 and serial["feasible"].dtype == bool


def test_dask_backend_matches_serial(inputs):
    distributed = pytest.importorskip("dask.distributed")
    serial = run_montecarlo(paper_design(), inputs, "serial", chunk=16)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            via_dask = run_montecarlo(paper_design(), inputs, "dask", chunk=16, scheduler_address=client)
    assert_frame_equal(serial, via_dask)


def test_montecarlo_study_writes_probabilities(tmp_path):
    from pathlib import Path

    from vipopt.cli import main

    root = Path(__file__).resolve().parents[1]
    (tmp_path / "design.toml").write_text((root / "studies" / "paper_design.toml").read_text())
    p = tmp_path / "mc.toml"
    p.write_text('[study]\nkind = "montecarlo"\ndesign = "design.toml"\n\n[montecarlo]\nsamples = 24\nbackend = "serial"\n')
    assert main(["run", str(p), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    prob = pd.read_csv(tmp_path / "r" / "mc" / "probabilities.csv")
    assert set(prob.requirement) >= {"isolation_rz", "torque_deviation_rz", "gain_margin_y"}
    assert prob.probability_met.between(0, 1).all()
    assert not prob.isna().any().any()
    samples = pd.read_csv(tmp_path / "r" / "mc" / "samples.csv")
    assert len(samples) == 24 and "array_damping_ratio" in samples
