"""The command line: ``main`` (the ``testbed`` app and its commands), ``campaign``
(``testbed campaign ...``) and ``search`` (``testbed break``). Each command imports what it
needs when it runs, so that ``testbed --help`` starts at once."""
