"""One module per ``t2fpv-bench`` sub-command; each exposes ``register(subparsers)``."""
