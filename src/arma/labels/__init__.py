"""Frame-level meta-action labels (paper App. C), long-interval labels and their validation."""

from arma.labels.config import LabelConfig, label_config
from arma.labels.labeler import LABELER_VERSION, LabelResult, label_meta_actions, label_scene
from arma.labels.long_interval import long_interval_labels
from arma.labels.meta_action import META_ACTION_NAMES, NUM_META_ACTIONS, MetaAction

__all__ = [
    "MetaAction", "NUM_META_ACTIONS", "META_ACTION_NAMES", "LabelConfig", "label_config", "label_meta_actions",
    "long_interval_labels", "label_scene", "LabelResult", "LABELER_VERSION",
]
