"""Planar geometry shared by data checks and metrics."""
