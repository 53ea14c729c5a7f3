"""``python -m simlink``: the plant simulator process (see ``simlink.app``)."""

from sitl_common.startup import mark

mark("sim:start")
from simlink.app import main  # noqa: E402

mark("sim:imported")

raise SystemExit(main())
