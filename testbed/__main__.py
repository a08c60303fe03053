"""``python -m testbed``: the command line, every command listed (``testbed --help``)."""

from testbed.cli import app

app(prog_name="testbed")
