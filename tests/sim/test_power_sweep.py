"""The power sweep's work units give the same answer whatever runs them (issue 20 part 3): this
process, a local process pool, a Dask cluster (the optional extra ``batak[cluster]``)."""

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from batak.cli import app
from batak.engine.protocol import load_protocol
from batak.sim.population import load_population
from batak.sim.power import Question
from batak.sim.power_sweep import CHUNK, executor, power_curve, units
from batak.sim.surrogate import design

PROTOCOL = load_protocol("wang2021")
POP = load_population()
Q = Question(effect="order", size=0.4, stat="signflip")
NS = [4, 7]
STUDIES = CHUNK + 30  # two units per N, the second one short
runner = CliRunner()


@pytest.fixture(scope="module")
def here():
    return power_curve(PROTOCOL, POP, Q, NS, STUDIES, seed=3)


def test_units_are_fixed_chunks_seeded_by_seed_n_and_chunk():
    work = units(design(PROTOCOL), POP, Q, NS, STUDIES, 3)
    assert [(u.n, u.chunk, u.studies) for u in work] == [(4, 0, CHUNK), (4, 1, 30),
                                                         (7, 0, CHUNK), (7, 1, 30)]


def test_a_process_pool_gives_exactly_the_answer_of_this_process(here):
    with executor(workers=2) as pool:
        assert pool is not None
        assert power_curve(PROTOCOL, POP, Q, NS, STUDIES, seed=3, executor=pool) == here
    with executor(workers=1) as none:
        assert none is None  # one worker: this process


def test_a_local_dask_cluster_gives_exactly_the_answer_of_this_process(here):
    pytest.importorskip("distributed", reason="Dask is the optional extra batak[cluster]: "
                                              "pip install 'batak[cluster]'")
    with executor("local", workers=2) as dask:
        assert type(dask).__module__.startswith("distributed")
        assert power_curve(PROTOCOL, POP, Q, NS, STUDIES, seed=3, executor=dask) == here


def test_batak_power_cluster_address_gives_the_local_answer():
    distributed = pytest.importorskip(
        "distributed", reason="Dask is the optional extra batak[cluster]: "
                              "pip install 'batak[cluster]'")
    args = ["power", "--effect", "order", "--size", "0.4", "--n", "4,7", "--studies",
            str(STUDIES), "--seed", "3", "--json"]
    local = runner.invoke(app, [*args, "--workers", "1"])
    assert local.exit_code == 0, local.output
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster:
        remote = runner.invoke(app, [*args, "--cluster", cluster.scheduler_address])
    assert remote.exit_code == 0, remote.output
    assert json.loads(remote.output) == json.loads(local.output)


def test_an_unreachable_cluster_is_one_line_and_a_non_zero_exit():
    pytest.importorskip("distributed", reason="Dask is the optional extra batak[cluster]: "
                                              "pip install 'batak[cluster]'")
    res = subprocess.run([sys.executable, "-m", "batak", "power", "--n", "4", "--studies",
                          "20", "--cluster", "tcp://127.0.0.1:9"], capture_output=True,
                         text=True, timeout=120, check=False)
    assert res.returncode != 0 and res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: --cluster tcp://127.0.0.1:9: no Dask scheduler reached")
