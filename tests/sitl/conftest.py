"""SITL tests start the real processes; the ``sitl_vehicle`` fixture comes from ``gcs_scripts.pytest_plugin``."""

from __future__ import annotations

import pytest

# Temporary while the fc and simlink process shells are being written: remove when both land.
pytest.importorskip("fc.app")
pytest.importorskip("simlink.app")
