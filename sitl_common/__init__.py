"""What the flight controller, the plant simulator and the GCS scripts share without importing each other:
configuration loading, and the one ENU <-> NED conversion."""
