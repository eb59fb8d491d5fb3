"""ARMA model: foundation trajectory generator, meta-action prediction and injection modules."""

from arma.models.batch import ModelBatch
from arma.models.cache import KVCache
from arma.models.config import ModelConfig, ModelConfigError, model_config
from arma.models.foundation import FoundationModel
from arma.models.fusion import MapContext
from arma.models.meta_action import MetaActionInjector, MetaActionPredictor
from arma.models.regression import RegressionModel, RegressionOutput

__all__ = ["FoundationModel", "KVCache", "MapContext", "MetaActionInjector", "MetaActionPredictor", "ModelBatch",
           "ModelConfig", "ModelConfigError", "RegressionModel", "RegressionOutput", "model_config"]
