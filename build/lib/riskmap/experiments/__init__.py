"""Experiments: the six-run sweep (plan, submit, status), Table 2, learning curves, galleries,
the demo, the in-domain base weights and re-evaluation. The top layer: nothing imports it."""
