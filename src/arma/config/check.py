"""``check_config(cfg, app)``: what every entry point calls first, so a bad key fails before any work."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from arma.config.validate import MISSING_VALUE, ConfigError, check_value


def plain_config(cfg: DictConfig) -> dict[str, Any]:
    """The composed config as plain containers, interpolations resolved, ``???`` kept (``hydra`` left out: Hydra
    checks its own node against its structured configs); an interpolation that does not resolve fails naming it."""
    out: dict[str, Any] = {}
    for key in cfg:
        if key == "hydra":
            continue
        try:
            if OmegaConf.is_missing(cfg, key):
                out[key] = MISSING_VALUE
                continue
            value = cfg[key]
            out[key] = OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
        except OmegaConfBaseException as err:
            raise ConfigError(f"{getattr(err, 'full_key', None) or key}: {getattr(err, 'msg', err)}") from None
    return out


def check_config(cfg: DictConfig, app: str) -> None:
    """Check the composed config of entry point ``app`` (``train``, ``evaluate``, ``generate``, ``prepare``) against
    its schema, then build the packages' typed configs from it; raises :class:`ConfigError` (one line per wrong
    type, unknown or missing key, each naming the full key), or the package's own error naming the key."""
    from arma.config.schema import APPS

    if app not in APPS:
        raise KeyError(f"no config schema for entry point {app!r} (known: {sorted(APPS)}; see arma.config.schema)")
    values = plain_config(cfg)
    errors = check_value(values, APPS[app], "")
    if errors:
        raise ConfigError("\n".join(errors))
    _check_values(cfg, values, app)


def _check_values(cfg: DictConfig, values: dict[str, Any], app: str) -> None:
    """Values of the right type that the packages refuse (ranges, sizes that do not fit, d_a / d_c)."""
    from arma.models.fast import SpeedConfig
    from arma.preprocess import cache

    cache.check_config(cfg)
    if "speed" in values:
        SpeedConfig.from_mapping(values["speed"])
    if app == "train":
        from arma.training.run import resolved_model_config

        resolved_model_config(cfg)
    elif app == "evaluate":
        from arma.evaluation.config import eval_config

        eval_config(values["eval"])
    elif app == "generate":
        from arma.rollout.sampling import SamplingConfig

        SamplingConfig.from_mapping(values["sampling"])
