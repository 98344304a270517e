"""``python -m app`` is the ``psmc-tuner`` command."""

from app.cli import main

raise SystemExit(main())
