"""``python -m simlink``: the plant simulator process (see ``simlink.app``)."""

from simlink.app import main

raise SystemExit(main())
