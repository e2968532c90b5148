"""``meta.json``'s controller block stays small: large arrays by shape and hash."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from magcarrier.rig.run.session import META_ARRAY_MAX, controller_meta


@dataclass(frozen=True)
class _Big:
    gain: float = 2.0
    small: np.ndarray = field(default_factory=lambda: np.arange(3.0))
    table: np.ndarray = field(default_factory=lambda: np.ones((51, 51, 4)))


def test_large_arrays_are_summarised_small_ones_kept():
    meta = controller_meta(_Big(), "force")
    p = meta["params"]
    assert p["gain"] == 2.0 and p["small"] == [0.0, 1.0, 2.0]
    table = np.ones((51, 51, 4))
    assert p["table"] == {
        "shape": [51, 51, 4],
        "sha256": hashlib.sha256(np.ascontiguousarray(table).tobytes()).hexdigest(),
    }
    assert len(json.dumps(meta)) < 1000
    assert table.size > META_ARRAY_MAX >= 3
    assert meta["output_unit"] == "N"
