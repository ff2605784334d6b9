"""Metrics: torchmetrics ``Metric`` classes that only accumulate, over a functional core."""
