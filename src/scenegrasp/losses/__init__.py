"""Losses: pure functions over tensors, shapes in the docstrings, the paper's equations cited."""
