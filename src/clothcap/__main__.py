"""``python -m clothcap`` runs the command line."""

from clothcap.cli import run

run()
