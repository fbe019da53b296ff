"""Sub-commands of ``dmpc``; each module exposes ``register(subparsers)``."""
