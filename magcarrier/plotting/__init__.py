"""Figures of the paper, one module per topic; notebooks call these, nothing more.

Every function takes SI inputs and converts to mm, µm or mT for the axes only.
"""

import matplotlib

matplotlib.use("Agg", force=False)
