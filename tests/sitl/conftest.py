"""Fixtures for SITL tests: the real processes on free ports."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

# Temporary while the fc and simlink process shells are being written: remove when both land.
pytest.importorskip("fc.app")
pytest.importorskip("simlink.app")

from gcs_scripts.client import Vehicle
from gcs_scripts.launch import Stack


@pytest.fixture
def stack_and_vehicle(tmp_path: Path) -> Iterator[tuple[Stack, Vehicle]]:
    """simlink (ground plane, landed at the origin) + fc on free ports, and a connected GCS client."""
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("initial_position_m: [0.0, 0.0, 0.0]\nground: true\n")
    vehicle = Vehicle("udpin:127.0.0.1:0")
    stack = Stack(speed="max", scenario=scenario, log_dir=tmp_path / "logs", sim_port=0, gcs_bind=0, api_bind=0,
                  api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9")
    stack.start()
    try:
        vehicle.wait_heartbeat(timeout_s=30.0)
        yield stack, vehicle
    finally:
        stack.stop()
        vehicle.close()
