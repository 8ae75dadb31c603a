"""``python -m plir_twin.model [--write|--check]``: regenerate or check models/."""

from plir_twin.model.mjcf import main

raise SystemExit(main())
