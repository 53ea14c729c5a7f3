"""Campaigns: many flights from a YAML spec (``spec``, ``runner``, ``executors``, ``results``, ``report``,
``replay``, ``cli``). The names the command line offers are here, so building ``sitl``'s parser imports no
campaign machinery (pyarrow, the runners)."""

EXECUTORS = ("local", "dask")  #: where the runs go: a local process pool, or a Dask cluster
THROUGH = ("inprocess", "sitl")  #: how a run is flown: in-process, or through the SITL stack
