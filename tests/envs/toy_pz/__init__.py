"""Hand-made PettingZoo environments for the multi-agent tests, importable as ``toy_pz.NAME``."""
