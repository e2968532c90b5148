"""The control reproductions of the paper (Fig 8 and Fig 15) as library functions.

The notebooks ``05_tracking_sim`` and ``08_steady_state`` only call these and plot.

* :func:`fig8` — three simulation tests on the paper scene's planned path with A-NPID
  on the paper's plant model (Eq 28), no disturbances (the paper's simulation):
  A/D hand gains at 1 mm/s, B/E the same gains at 250 µm/s, C/F tuned gains
  (``data/gains/*_tuned.json``, differential evolution) at 1 mm/s.
* :func:`fig15` — steady-state error of PID and A-NPID with the goal 0.6 mm from the
  reservoir wall (``data/scenes/wall_goal.toml``) where the meniscus acts, at the
  paper's experimental average speeds (35, 44, 58 µm/s), for the hand and the tuned
  gain sets, meniscus on and off, 1 µm measurement noise, 30 fps, one frame latency.
  "PID" is the A-NPID's linear part (adaptation and τ terms off), as in the paper.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from magcarrier.disturbances import Disturbances, Meniscus
from magcarrier.metrics import Metrics
from magcarrier.simulate import SimResult, System, simulate
from magcarrier.tuning import GAINS_DIR, controller_from_gains, load_gains

__all__ = [
    "FIG8_PAPER_ISE",
    "FIG15_SPEEDS",
    "Fig8Test",
    "Fig15Row",
    "fig8",
    "fig15",
    "gain_set",
    "planned",
]

#: Paper's Fig 8 ISEs per test (x, y), mm²·s.
FIG8_PAPER_ISE = {"A": (0.21, 0.31), "B": (0.28, 0.21), "C": (4e-4, 4e-4)}
#: Paper's experimental average speeds (Fig 13/15), m/s.
FIG15_SPEEDS = (35e-6, 44e-6, 58e-6)
#: Paper's Fig 15 steady-state errors, µm (A-NPID ≈ 4, PID ≈ 150 "in the best case").
FIG15_PAPER_SSE_UM = {"anpid": 4.0, "pid": 150.0}

_LINEAR = ("tf", "kp", "ki", "kd")


@functools.lru_cache(maxsize=8)
def planned(scene_name: str) -> tuple[Any, np.ndarray]:
    """``(scene, APF path (n, 2) m)`` of a shipped scene (cached)."""
    from magcarrier.planner import plan
    from magcarrier.scene import Scene, scene_path

    scene = Scene.load(scene_path(scene_name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(scene)
    if result.status != "reached":
        raise RuntimeError(f"planner did not reach the goal of {scene_name!r}: {result.status}")
    return scene, result.path


def gain_set(name: str, kind: str = "anpid") -> dict[str, Any]:
    """Loop-unit gains of ``data/gains/anpid_<name>.json`` for ``kind`` ("pid": linear part)."""
    _, gains = load_gains(GAINS_DIR / f"anpid_{name}.json")
    if kind == "pid":
        return {k: v for k, v in gains.items() if k in _LINEAR}
    return gains


@dataclass(frozen=True, eq=False)
class Fig8Test:
    """One Fig 8 test: its label, speed, gain set, the run and its metrics."""

    label: str
    speed: float
    gains: str
    result: SimResult
    metrics: Metrics


def fig8(*, quick: bool = False, model: str = "paper") -> tuple[Any, np.ndarray, list[Fig8Test]]:
    """Run the three Fig 8 tests.

    Parameters
    ----------
    quick : bool
        Shorter settling (1 s instead of 3 s).
    model : {"paper", "full"}
        Plant model level.

    Returns
    -------
    scene, path, tests
        The paper scene, its APF path (m) and the tests A, B, C.
    """
    from magcarrier.trajectory import Trajectory

    scene, path = planned("paper")
    system = System.build(model)
    settle = 1.0 if quick else 3.0
    out = []
    for label, speed, gains in (("A", 1e-3, "hand"), ("B", 250e-6, "hand"), ("C", 1e-3, "tuned")):
        ctrl = controller_from_gains("anpid", gain_set(gains), system)
        traj = Trajectory.from_path(path, speed=speed)
        res = simulate(traj, ctrl, system, settle_time=settle)
        out.append(Fig8Test(label, speed, gains, res, res.metrics(scene)))
    return scene, path, out


@dataclass(frozen=True)
class Fig15Scenario:
    """A plant/actuator variant of the Fig 15 experiment.

    Parameters
    ----------
    label : str
        Name used in keys, plots and report rows.
    model : {"paper", "full"}
        Plant model level.
    core_factor : float or None
        Coil core factor (None: the paper's 100).
    current_levels : int
        Current quantisation (255: 8-bit PWM; 0: continuous).
    meniscus : tuple of bool
        Run with the meniscus on and/or off.
    """

    label: str
    model: str = "paper"
    core_factor: float | None = None
    current_levels: int = 0
    meniscus: tuple[bool, ...] = (True, False)


def default_scenarios(quick: bool = False) -> tuple[Fig15Scenario, ...]:
    """The Fig 15 variants: paper and full model; paper model with 8-bit PWM currents at
    the paper's μr = 100 and at the physically estimated core factor."""
    from magcarrier.simulate import physical_core_factor

    if quick:
        return (Fig15Scenario("paper model", meniscus=(True,)),)
    cf = physical_core_factor()
    return (
        Fig15Scenario("paper model"),
        Fig15Scenario("full model", model="full"),
        Fig15Scenario("paper model, 8-bit PWM", current_levels=255, meniscus=(True,)),
        Fig15Scenario(
            f"paper model, core {cf:.1f}x, 8-bit PWM",
            core_factor=cf,
            current_levels=255,
            meniscus=(True,),
        ),
    )


@dataclass(frozen=True)
class Fig15Row:
    """Steady-state error of one configuration at each speed (µm)."""

    scenario: str
    gains: str
    controller: str
    meniscus: bool
    speeds: tuple[float, ...]
    sse_um: tuple[float, ...]
    ise_mm2s: tuple[float, ...]
    reached: tuple[bool, ...]
    diverged: tuple[bool, ...]


def fig15(
    *,
    speeds: Sequence[float] = FIG15_SPEEDS,
    gain_sets: Sequence[str] = ("tuned", "hand"),
    scenarios: Sequence[Fig15Scenario] | None = None,
    noise_std: float = 1e-6,
    settle_time: float = 3.0,
    seed: int = 0,
) -> tuple[Any, np.ndarray, list[Fig15Row], dict[str, SimResult]]:
    """Run the Fig 15 comparison (all speeds of one configuration in one batch).

    Returns
    -------
    scene, path, rows, runs
        The wall scene, its path, one :class:`Fig15Row` per configuration, and the runs
        keyed ``"<scenario>/<gains>/<controller>/<meniscus on|off>"``.
    """
    from magcarrier.trajectory import Trajectory

    scene, path = planned("wall_goal")
    trajs = [Trajectory.from_path(path, speed=v) for v in speeds]
    rows, runs = [], {}
    for sc in scenarios if scenarios is not None else default_scenarios():
        system = System.build(sc.model, core_factor=sc.core_factor)
        for gains in gain_sets:
            for men in sc.meniscus:
                dist = Disturbances(
                    meniscus=Meniscus() if men else None,
                    noise_std=noise_std,
                    current_levels=sc.current_levels,
                )
                for kind in ("pid", "anpid"):
                    ctrl = controller_from_gains(kind, gain_set(gains, kind), system)
                    res = simulate(
                        trajs, ctrl, system, disturbances=dist, seed=seed, settle_time=settle_time
                    )
                    m = res.metrics(scene)
                    runs[f"{sc.label}/{gains}/{kind}/{'on' if men else 'off'}"] = res
                    rows.append(
                        Fig15Row(
                            sc.label,
                            gains,
                            kind,
                            men,
                            tuple(float(v) for v in speeds),
                            tuple(float(v) for v in m.sse * 1e6),
                            tuple(float(v) for v in m.ise.sum(axis=1) * 1e6),
                            tuple(bool(v) for v in m.reached),
                            tuple(bool(v) for v in res.info["diverged"]),
                        )
                    )
    return scene, path, rows, runs
