"""Subcommands of the ``rtctl`` CLI, one module each (see rtctl/cli.py)."""
