"""One module a command; each has ``register(subparsers)`` and a handler returning an exit code."""
