"""``python -m plir_twin ARGS``: the ``plir`` command."""

from plir_twin.apps.cli import main

raise SystemExit(main())
