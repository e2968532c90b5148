"""Shared test configuration: a deterministic hypothesis profile for CI."""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
    max_examples=50,
)
settings.register_profile("dev", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else "dev")

LONGEST_FIRST = (
    "test_notebooks.py",
    "test_docs_site.py",
    "test_wheel.py",
    "test_sweep.py",
    "test_rig_calibration_study.py",
    "test_live_view.py",
    "test_pipeline.py",
    "test_rig_e2e.py",
    "test_lab_notebook.py",
    "test_calibration_fit.py",
    "test_rig_faults.py",
    "test_adaptation.py",
    "test_fuzz_cli.py",
    "test_controllers.py",
    "test_firmware_sim.py",
    "test_plant.py",
    "test_actuation.py",
)
"""Test files that take longest (seconds to minutes; measured with ``--durations``), longest
first. pytest-xdist's ``--dist loadfile`` hands out files in collection order when told not
to reorder them (``--no-loadscope-reorder``, in ``pyproject.toml``'s ``addopts``; by default
it starts with the files that hold the most tests), so starting these first keeps one
process from being left alone with a long file at the end."""


def pytest_configure(config):
    """In the pytest-xdist controller, before its workers start: each worker (and every
    process it starts) gets its share of the cores for its thread pools
    (:func:`magcarrier.cores.share_cores`; one thread each with ``-n 2`` on two cores)."""
    workers = getattr(config.option, "numprocesses", None)
    if isinstance(workers, int) and workers > 0 and not hasattr(config, "workerinput"):
        from magcarrier.cores import share_cores

        share_cores(workers)


def pytest_collection_modifyitems(config, items):
    """Collect :data:`LONGEST_FIRST`'s files first, in that order; the rest as they were."""
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # a stable sort
