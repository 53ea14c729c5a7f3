"""SITL tests start the real processes; the ``sitl_vehicle`` fixture comes from ``gcs_scripts.pytest_plugin``."""
