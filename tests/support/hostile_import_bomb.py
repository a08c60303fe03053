"""A module that raises when imported: the corpus's ``target`` that fails on import."""

raise RuntimeError("this module refuses to be imported")
