"""SITL tests start the real processes; the ``sitl_vehicle`` fixture comes from
``gcs_scripts.station.pytest_plugin``."""
