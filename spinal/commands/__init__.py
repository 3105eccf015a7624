"""One module per subcommand. Each exposes ``register(subparsers)`` and sets ``func`` on its parser.

The function receives the parsed ``argparse.Namespace`` and returns the exit status.
"""
