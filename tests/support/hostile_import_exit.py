"""A module that exits the interpreter when imported: the corpus's ``target`` that calls
``sys.exit`` on import (a script's habit)."""

import sys

sys.exit(3)
