"""PX4 SITL's per-instance UDP port layout, the defaults of both processes and of the launcher (instance N)."""

from __future__ import annotations

PLANT_BASE = 4560  #: simlink binds 127.0.0.1:4560+N; fc's plant link sends there
