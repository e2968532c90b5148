"""Seeded simulated-rig runs: found again by name, paired by seed."""

from __future__ import annotations

import pytest

from magcarrier.rig.boards import seeded_runs
from magcarrier.validation import ParameterError


def test_recorded_runs_are_found_by_scene_kind_and_seed_newest_last(tmp_path):
    for name in ("20260101T000000Z-straight-mpc-seed01", "20260102T000000Z-straight-mpc-seed01",
                 "20260101T000000Z-straight-anpid-seed01", "20260101T000000Z-wall_goal-mpc-seed01",
                 "20260101T000000Z-straight-pid-seed02", "notes-straight-mpc-seed03"):  # fmt: skip
        (tmp_path / name).mkdir()
    found = seeded_runs.recorded(tmp_path, "straight", ("anpid", "mpc"))
    assert set(found) == {("mpc", 1), ("anpid", 1)}
    assert found["mpc", 1].name.startswith("20260102")  # the newest of a name


def test_pairing_needs_a_seed_with_a_run_of_every_controller(tmp_path):
    paths = {("mpc", 1): tmp_path, ("anpid", 2): tmp_path}
    with pytest.raises(ParameterError, match="a run of each of"):
        seeded_runs.pair_by_seed(paths, ("anpid", "mpc"), ("m",), lambda ds: (0.0,))
