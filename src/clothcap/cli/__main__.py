"""``python -m clothcap.cli``: the ``clothcap`` command."""

from clothcap.cli import run

run()
