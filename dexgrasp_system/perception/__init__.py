"""Camera model, depth to clouds, segmentation, partial-view rendering and BPS."""
