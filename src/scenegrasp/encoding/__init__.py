"""How stage 2's output channels encode objects, and how they decode: rotation representations,
the pose vector of a cell (absolute or image-anchored), yaw bins, the NOCS-map fit and heatmap
peaks. Pure tensor maths shared by the targets, the losses, the metrics and the decoder
(docs/stage2.md#decoding)."""
