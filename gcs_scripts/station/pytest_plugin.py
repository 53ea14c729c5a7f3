"""pytest plugin: a SITL vehicle for your own mission-script tests.

Installed with this package (entry point ``pytest11: sitl``), it provides the fixture ``sitl_vehicle``: a
simlink + fc stack on free UDP ports (ground plane, landed at the origin, lockstep as fast as the machine
allows) and a connected ``gcs_scripts.station.client.Vehicle`` (heartbeat and position already received: ready to arm).
The stack is stopped after the test; its logs are in the test's ``tmp_path / "sitl"``.

Both processes are forked from a zygote (``gcs_scripts.station.zygote``: one per pytest process, so one per
pytest-xdist worker, started once a collected test asks for a vehicle and stopped at the session's end), so
only the first vehicle of a session pays the interpreter, the imports and the kernels' load; ``SITL_ZYGOTE=0``
execs them instead. The fixture ``sitl_zygote`` is that zygote (``None`` when off), for tests that build their
own ``Stack(zygote=...)``.

    def test_takeoff(sitl_vehicle):
        sitl_vehicle.fly(lambda t: Setpoint(pos=(0.0, 0.0, 2.0)), duration_s=5.0)
        assert sitl_vehicle.last["LOCAL_POSITION_NED"].z == pytest.approx(-2.0, abs=0.1)

Mark a test with ``@pytest.mark.sitl_scenario(initial_position_m=[0, 0, 5], ground=False, speed="max")`` to
change the scenario; ``world="realistic"`` (a named world or world YAML, ``simlink/worlds``) puts the vehicle in
another world; ``fc_config`` (a mapping) overrides the flight controller's configuration; ``foxglove=True``
serves the vehicle live on a Foxglove WebSocket on a free port (``sitl_vehicle.foxglove``: the
``gcs_scripts.station.foxglove_live.LiveServer``, its ``.port``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.client import warm_up as client_warm_up
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.zygote import Zygote, enabled


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "sitl_scenario(**world): world and fc overrides for the sitl_vehicle fixture")


@contextmanager
def session_zygote() -> Iterator[Zygote | None]:
    """The zygote of a session (started here: it warms up while the first stack is asked for, and stops on the
    way out), or ``None`` with ``SITL_ZYGOTE=0``: what ``sitl_zygote`` is."""
    if not enabled():
        yield None
        return
    zygote = Zygote().start()
    try:
        yield zygote
    finally:
        zygote.close()


@contextmanager
def vehicle_stack(root: Path, options: dict[str, Any], zygote: Zygote | None) -> Iterator[Vehicle]:
    """What ``sitl_vehicle`` is: a connected client of a fresh stack (``options``: the ``sitl_scenario`` marker's),
    its files and logs in ``root``, its processes forked from ``zygote`` (``None``: exec'd); stopped on exit."""
    options = dict(options)
    speed = str(options.pop("speed", "max"))
    fc_overrides = options.pop("fc_config", None)
    world_name = options.pop("world", None)
    live = None
    if options.pop("foxglove", False):
        from gcs_scripts.station.foxglove_live import LiveServer  # foxglove-sdk only for the tests that ask for it

        live = LiveServer(port=0)
    world = {"initial_position_m": [0.0, 0.0, 0.0], "ground": True, **options}
    root.mkdir(parents=True, exist_ok=True)
    scenario = root / "scenario.yaml"
    scenario.write_text(yaml.safe_dump(world), encoding="utf-8")
    fc_config = None
    if fc_overrides:
        fc_config = root / "fc.yaml"
        fc_config.write_text(yaml.safe_dump(fc_overrides), encoding="utf-8")
    vehicle = Vehicle("udpin:127.0.0.1:0", sync=True)  # fly() is deterministic (SIM_OF_WAIT, docs/sitl.md)
    stack = Stack(speed=speed, scenario=scenario, world=world_name, fc_config=fc_config, log_dir=root, sim_port=0,
                  gcs_bind=0, api_bind=0, api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9",
                  env={} if live is None else live.env(0), zygote=zygote)
    try:
        stack.spawn()
        client_warm_up()  # (the dialect the first message needs, imported while the processes start)
        stack.wait_ready()
        vehicle.stack = stack  # type: ignore[attr-defined]
        vehicle.foxglove = live  # type: ignore[attr-defined]
        vehicle.wait_heartbeat(timeout_s=30.0)
        # Ready to arm once fc has the plant's state (its position telemetry starts with the first state).
        vehicle.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", timeout_s=30.0, what="LOCAL_POSITION_NED")
        yield vehicle
    finally:
        stack.stop()
        vehicle.close()
        if live is not None:
            live.close()


_EARLY = pytest.StashKey[Zygote]()


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start the zygote as soon as a collected test will want it: it warms up while the tests before run."""
    if enabled() and any({"sitl_vehicle", "sitl_zygote"} & set(getattr(item, "fixturenames", ()))
                         for item in session.items):
        session.config.stash[_EARLY] = Zygote().start()


def pytest_unconfigure(config: pytest.Config) -> None:
    early = config.stash.get(_EARLY, None)
    if early is not None:
        early.close()


@pytest.fixture(scope="session")
def sitl_zygote(request: pytest.FixtureRequest) -> Iterator[Zygote | None]:
    """This pytest process's zygote (the one started at collection, else ``session_zygote``'s), or ``None`` with
    ``SITL_ZYGOTE=0``."""
    early = request.config.stash.get(_EARLY, None)
    if early is not None:
        yield early
        return
    with session_zygote() as zygote:
        yield zygote


@pytest.fixture
def sitl_vehicle(request: pytest.FixtureRequest, tmp_path: Path, sitl_zygote: Zygote | None) -> Iterator[Vehicle]:
    """A connected client of a fresh SITL stack on free ports; ``.stack`` is the running ``Stack``."""
    marker = request.node.get_closest_marker("sitl_scenario")
    with vehicle_stack(tmp_path / "sitl", dict(marker.kwargs) if marker else {}, sitl_zygote) as vehicle:
        yield vehicle
