"""Synthetic table-top scenes: layout, rendering, sensor noise, scene grasps, and the generator job."""
