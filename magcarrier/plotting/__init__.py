"""Figures of the paper, one module per experiment; notebooks call these, nothing more.

Every function takes SI inputs and converts to mm, µm or mT for the axes only. A
function returning a whole Figure is ``plot_<png stem>`` and lives in the module named
like its experiment (``magcarrier.plotting.coil_field.plot_fig03_axial_field``); one
drawing into a given Axes is ``draw_<what>(ax, ...)``. Only the shared drawing helper is
re-exported here, the per-figure functions are imported from their modules.
"""

import matplotlib

# Headless backend before anything imports pyplot (figures are saved, never shown).
matplotlib.use("Agg", force=False)

from magcarrier.plotting.scene import draw_scene

__all__ = ["draw_scene"]
