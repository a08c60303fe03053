"""Tests of the ecosystem interfaces: PettingZoo, Gymnasium, bring-your-own policies."""
