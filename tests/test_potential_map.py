"""The repulsive potential on a grid: the APF's own potential, clipped for display."""

import numpy as np

from magcarrier.planning.apf import APFParams, repulsive_potential
from magcarrier.planning.potential_map import potential_grid
from magcarrier.planning.scene import Scene, scene_path


def test_potential_grid_is_the_clipped_repulsive_potential():
    scene, params = Scene.load(scene_path("paper")), APFParams()
    x, y, u = potential_grid(scene, params, half_width=1e-3, n=9)
    assert x.shape == y.shape == u.shape == (9, 9)
    assert x[0, 0] == y[0, 0] == -1e-3 and x[-1, -1] == y[-1, -1] == 1e-3
    cap = 0.5 * params.eta * (3.0 / params.q_star) ** 2
    raw = repulsive_potential(scene, np.stack([x, y], axis=-1), params)
    np.testing.assert_array_equal(u, np.minimum(raw, cap))
    _, _, u_low = potential_grid(scene, params, half_width=1e-3, n=9, cap=0.0)
    assert np.all(u_low <= 0.0)
