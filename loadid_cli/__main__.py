"""``python -m loadid_cli``."""

from loadid_cli.cli import run

run()
