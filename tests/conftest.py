"""Fixtures shared by the test modules."""

import pytest
from slurm_local import LocalSlurmCluster


@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    """A real single-node SLURM per test module; its daemons are stopped by pid at the end."""
    cluster = LocalSlurmCluster(tmp_path_factory.mktemp("slurm"))
    cluster.start()
    try:
        yield cluster
    finally:
        cluster.stop()
        assert all(p.poll() is not None for p in cluster.procs.values())
