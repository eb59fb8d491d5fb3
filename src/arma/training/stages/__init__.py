"""Training stages (paper §4): foundation; meta and joint build on it."""
