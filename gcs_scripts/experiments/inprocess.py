"""The in-process runner: one flight of a case through the in-process closed loop, no sockets.

``run_case`` flies one ``BatchRun`` through ``gcs_scripts.experiments.campaign.batch.fly_batch`` (the one closed loop:
fc's
cascade and the plant's world pipeline, exchanged at the lockstep rate, compiled): the reference the SITL stack
is held against. Case time starts at release (t = 0).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gcs_scripts.experiments.campaign.batch import BatchRun, DivergedError, fly_batch
from gcs_scripts.experiments.cases import CaseBook
from gcs_scripts.experiments.trace import Trace
from simlink.world.config import WorldConfig

__all__ = ["DivergedError", "run_case"]


def run_case(
    book: CaseBook,
    name: str,
    *,
    controller: str,
    fc_config: str | Path | None = None,
    sim_config: str | Path | None = None,
    fc_overrides: dict[str, Any] | None = None,
    sim_overrides: dict[str, Any] | None = None,
    scenario_overrides: dict[str, Any] | None = None,
    world: WorldConfig | str | None = None,
    seed: int | None = None,
    divergence_m: float | None = None,
    record: bool = True,
) -> Trace | None:
    """Fly case ``name`` with the named ``controller`` of the case book (``pd``, ``pd_eso``, ...) in ``world``
    (a ``WorldConfig``, a world name or file; default ideal) and return its trace (``None`` if not recording).

    ``fc_overrides`` lays over the controller's configuration, ``sim_overrides`` over the plant's,
    ``scenario_overrides`` over the case's own fields (duration_s, initial_position_m, disturbance, ...) and,
    under its ``world`` key, over the world's. ``seed`` becomes the world's seed (its noise, wind and dropouts).
    ``divergence_m``: stop early with ``DivergedError`` once the state is not finite or the position is farther
    from the reference than this plus the distance at release (checked every 10 ms of case time)."""
    run = BatchRun(name, controller, fc_config=fc_config, sim_config=sim_config, fc_overrides=fc_overrides,
                   sim_overrides=sim_overrides, scenario_overrides=scenario_overrides, world=world, seed=seed,
                   divergence_m=divergence_m)
    (outcome,) = fly_batch(book, [run], record=record)
    if isinstance(outcome, DivergedError):
        raise outcome
    return outcome
