"""What the flight controller, the plant simulator and the GCS scripts share without importing each other:
configuration loading, and the one ENU <-> NED conversion."""

from sitl_common.jit import refresh_cache

refresh_cache()  # before any kernel loads: numba's cache is keyed on the compiling file only (sitl_common.jit)
