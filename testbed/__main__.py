"""``python -m testbed``: the command line, every command listed (``testbed --help``)."""

from testbed.cli.main import app

if __name__ == "__main__":  # imported as a module (set-up's bytecode warming): nothing runs
    app(prog_name="testbed")
