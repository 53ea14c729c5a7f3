"""``python -m fc``: the flight-controller process (same as the ``sitl-fc`` console script)."""

from fc.app import main

raise SystemExit(main())
