"""``python -m simrig``: the simulated rig's command line."""

from simrig.cli import main

raise SystemExit(main())
