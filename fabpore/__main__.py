"""``python -m fabpore`` runs the command-line tool."""

from fabpore.cli import run

run()
