"""``python -m controller``: the controller's command line."""

from controller.cli import main

raise SystemExit(main())
