"""Preprocessing: Scenes → cached training samples (tokens, labels, agent selection, map inputs)."""
