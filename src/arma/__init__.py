"""arma: Autoregressive Meta-Actions for unified controllable trajectory generation."""

__version__ = "0.1.0"
