"""Metrics over scenes and arrays only (they score anyone's rollouts): displacement errors, baselines."""
