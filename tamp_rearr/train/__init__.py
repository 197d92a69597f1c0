"""Data generation and training loops for the learned modules (not imported at run time)."""
