"""Examples of bring-your-own policies (importable from the repository root as ``examples.*``)."""
