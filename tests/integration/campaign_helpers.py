"""Small campaigns for the campaign tests: short hovering flights of the z gust case."""

from __future__ import annotations

from pathlib import Path

import yaml

# Hover at the goal for 2 s with a 1 s gust: every run is ~2 simulated seconds. The amplitude grid holds 0 (the
# z-gust metrics raise without a gust: a failed row), the thrust choice a plant too weak to hover (diverged).
MIXED = {
    "name": "mixed",
    "case": "z_gust",
    "controllers": ["pd", "pd_eso"],
    "samples": 3,
    "seed": 5,
    "divergence": {"max_error_m": 2.0},
    "fixed": {
        "scenario.duration_s": 2.0,
        "scenario.initial_position_m": [5.0, 5.0, 10.0],
        "scenario.disturbance[0].start_s": 0.5,
        "scenario.disturbance[0].end_s": 1.5,
    },
    "dimensions": {
        "scenario.disturbance[0].amplitude": {"grid": [0.0, 2.0, 4.0]},
        "sim.vehicle.mass_kg": {"uniform": [0.9, 1.2]},
        "sim.vehicle.thrust_max_mps2": {"choice": [39.2, 5.0], "p": [0.5, 0.5]},
    },
}


def write_spec(tmp: Path, data: dict | None = None, **over: object) -> Path:
    spec = dict(MIXED if data is None else data)
    spec.update(over)
    path = tmp / f"{spec['name']}.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False), encoding="utf-8")
    return path


def rows_without_wall(table) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in table.to_pylist()]
