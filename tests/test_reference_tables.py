"""A process that runs many scenarios keeps their tabulated references: the same bits, and each
run gets a table of its own."""

import numpy as np
import pytest

import wmr_mj.build as build_module
from wmr_mj.build import build, keep_references
from wmr_mj.scenario import resolve


@pytest.fixture
def kept():
    keep_references(2)
    yield
    keep_references(0)


def _sc(traj: str = "leaf", **over):
    return resolve(None, {"plant": "analytic", "duration": 2.0, "trajectory.name": traj, **over})


def test_a_kept_table_is_the_same_bits_and_each_run_gets_its_own(kept):
    fresh = build(_sc()).ref  # tabulated, and now kept
    keep_references(0)
    alone = build(_sc()).ref
    keep_references(2)
    first, second = build(_sc()).ref, build(_sc()).ref
    assert np.array_equal(fresh, alone) and np.array_equal(first, alone)
    assert np.array_equal(second, alone)
    assert not np.shares_memory(first, second)
    first[:] = 0.0  # a run that re-plans edits its own table, never the next run's
    assert np.array_equal(build(_sc()).ref, alone)


def test_only_the_last_few_are_kept_and_a_different_table_is_not_confused(kept):
    circle, leaf = build(_sc("circle")).ref, build(_sc("leaf")).ref
    build(_sc("circle", **{"trajectory.radius": 3.0}))
    assert len(build_module._KEPT) == 2
    assert not np.array_equal(build(_sc("circle", **{"trajectory.radius": 3.0})).ref, circle)
    assert np.array_equal(build(_sc("leaf")).ref, leaf)
    assert build(_sc("leaf", duration=1.0)).ref.shape[0] == leaf.shape[0] // 2


def test_nothing_is_kept_by_default():
    assert build_module._KEEP == 0
    build(_sc())
    assert not build_module._KEPT


def test_a_serial_batch_keeps_tables_only_while_it_runs(tmp_path):
    from wmr_mj.engine import Job, Serial, execute

    docs = execute([Job(f"r{i}", _sc("circle", duration=0.2)) for i in range(2)], tmp_path,
                   Serial())
    assert [d["status"] for d in docs] == ["ok", "ok"]
    assert build_module._KEEP == 0 and not build_module._KEPT
