"""``python -m magcarrier`` is the ``magcarrier`` command."""

from magcarrier.cli import main

raise SystemExit(main())
