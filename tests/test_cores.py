"""Thread-pool shares of the cores: the arithmetic, the OS's answer, the environment."""

from __future__ import annotations

import os

import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier import cores
from magcarrier.validation import ParameterError


def test_usable_cores_is_the_affinity_set_and_falls_back_to_the_cpu_count(monkeypatch):
    if hasattr(os, "sched_getaffinity"):
        assert cores.usable_cores() == len(os.sched_getaffinity(0))
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 6)
    assert cores.usable_cores() == 6
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # unknown: one core
    assert cores.usable_cores() == 1


@given(n_cores=st.integers(1, 256), processes=st.integers(1, 64))
def test_each_process_gets_its_whole_share_and_at_least_one(n_cores, processes):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cores, "usable_cores", lambda: n_cores)
        k = cores.threads_each(processes)
    assert k >= 1
    if processes <= n_cores:
        assert k * processes <= n_cores < (k + 1) * processes  # no more threads than cores
    else:
        assert k == 1


def test_two_processes_on_two_cores_get_one_thread_each(monkeypatch):
    monkeypatch.setattr(cores, "usable_cores", lambda: 2)
    assert cores.threads_each(2) == 1 and cores.threads_each(1) == 2


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "2", None])
def test_processes_must_be_a_positive_integer(bad):
    with pytest.raises(ParameterError, match="processes"):
        cores.threads_each(bad)
    with pytest.raises(ParameterError, match="processes"):
        cores.share_cores(bad, {})


def test_share_cores_sets_what_is_missing_and_keeps_what_the_caller_set(monkeypatch):
    monkeypatch.setattr(cores, "usable_cores", lambda: 8)
    env = {"OPENBLAS_NUM_THREADS": "3", "PATH": "/bin"}
    added = cores.share_cores(2, env)
    assert added == {"NUMBA_NUM_THREADS": "4"}
    assert env == {"OPENBLAS_NUM_THREADS": "3", "NUMBA_NUM_THREADS": "4", "PATH": "/bin"}
    assert cores.share_cores(2, env) == {}  # nothing left to set


def test_share_cores_changes_this_process_environment_by_default(monkeypatch):
    monkeypatch.setattr(cores, "usable_cores", lambda: 4)
    for name in cores.THREAD_POOL_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    assert cores.share_cores(4) == dict.fromkeys(cores.THREAD_POOL_VARIABLES, "1")
    assert all(os.environ[name] == "1" for name in cores.THREAD_POOL_VARIABLES)
