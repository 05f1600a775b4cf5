"""Monte Carlo on a Dask cluster gives the same bits as a local run."""

from __future__ import annotations

import numpy as np


from tests.conftest import PLANTS


def test_same_seed_same_traces_locally_and_on_a_dask_cluster():
    from distributed import LocalCluster

    from maglevctl.simulate.dask_cluster import monte_carlo_dask
    from maglevctl.simulate.engine import Experiment, monte_carlo, rk4_substeps
    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.stage import run_design_local
    from maglevctl.remote.stage import run_design_remote

    loaded = load_spec_file(PLANTS / "single_maglev.yaml")
    design = run_design_remote(loaded.spec, run_design_local(loaded).design, per_delay=False).design
    remote, kalman = design.remote, design.kalman
    exp = Experiment(spec=loaded.spec, local=design.local, remote=remote, kalman=kalman, duration=1.2,
                     uncertainty=True, substeps=rk4_substeps(loaded.spec))
    local = monte_carlo(exp, 6, seed=5, chunk=6, keep_traces=True)
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        remote_mc = monte_carlo_dask(exp, 6, seed=5, address=cluster.scheduler_address, chunk=2, keep_traces=True)
    for key in local.traces:
        np.testing.assert_array_equal(remote_mc.traces[key], local.traces[key])
    for key in ("fall_time", "peak_error", "final_error"):
        np.testing.assert_array_equal(getattr(remote_mc, key), getattr(local, key))
