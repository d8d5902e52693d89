"""``python -m mjcoop.cli``: the same as the ``mjcoop`` command."""

from mjcoop.cli import main

raise SystemExit(main())
