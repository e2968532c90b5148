"""Gain configurations in shared batches: the same runs as one at a time, identical ones once."""

import numpy as np
import pytest

from magcarrier.control.disturbances import Disturbances, Meniscus
from magcarrier.control.gain_batches import run_configs
from magcarrier.control.gains import controller_from_gains
from magcarrier.control.simulator import System, simulate
from magcarrier.experiments._common import gain_set, planned
from magcarrier.planning.trajectory import Trajectory


@pytest.mark.slow
def test_run_configs_batch_equals_separate_runs_and_shares_identical_ones():
    _, path = planned("wall_goal")
    trajs = [Trajectory.from_path(path, speed=v) for v in (58e-6, 80e-6)]
    system = System.build("paper")
    dist = Disturbances(meniscus=Meniscus(), noise_std=1e-6)
    tuned = gain_set("tuned")
    configs = {
        ("hand", "anpid"): gain_set("hand"),
        ("tuned", "anpid"): tuned,
        ("hand", "pid"): gain_set("hand", "pid"),
        ("again", "pid"): gain_set("hand", "pid"),
    }
    out = run_configs(configs, trajs, system, None, dist, [0, 1], 0.5)
    assert list(out) == list(configs)
    assert out["hand", "pid"] is out["again", "pid"]
    one = simulate(
        trajs,
        controller_from_gains("anpid", tuned, system),
        system,
        disturbances=dist,
        seed=[0, 1],
        settle_time=0.5,
    )
    np.testing.assert_allclose(out["tuned", "anpid"].pos, one.pos, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["tuned", "anpid"].gains["ki"], one.gains["ki"], rtol=1e-12)
    assert out["tuned", "anpid"].batch == 2
