"""Typed configs: every entry point checks its composed Hydra config against a schema before any work."""

from arma.config.check import check_config, plain_config
from arma.config.validate import ConfigError

__all__ = ["ConfigError", "check_config", "plain_config"]
