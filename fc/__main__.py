"""``python -m fc``: the flight-controller process (same as the ``sitl-fc`` console script)."""

from sitl_common.startup import mark

mark("fc:start")
from fc.app import main  # noqa: E402

mark("fc:imported")

raise SystemExit(main())
