"""Experiments made of many runs: the report's Table I (and later sweeps and reports)."""
