"""Sub-commands of ``magcarrier``: one module each, each with ``register(subparsers)``."""
