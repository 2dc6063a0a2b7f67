"""Axiomatic matchers (descriptor functional maps, ZoomOut, nearest neighbour) on numpy arrays."""
