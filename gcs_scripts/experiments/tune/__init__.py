"""``sitl tune``: gains that hold over a distribution of worlds, found with Optuna (``spec``, ``study``,
``report``). The names the command line offers are here, so building ``sitl``'s parser imports no tuning
machinery (Optuna, the runners)."""

SAMPLERS = ("tpe", "cmaes")  #: Optuna's TPE and CMA-ES samplers
