"""Greedy flights, the baselines and the report (the paper's §V)."""
