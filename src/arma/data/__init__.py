"""Scene schema, data sources (SUMO, WOMD) and prepared-split storage."""

from arma.data.codes import AgentType, MapType, SignalState
from arma.data.scene import CURRENT_INDEX, DT, NUM_STEPS, IdLists, Scene, SceneError
from arma.data.split import iter_scenes, scene_files

__all__ = [
    "AgentType", "MapType", "SignalState", "Scene", "SceneError", "IdLists", "iter_scenes", "scene_files",
    "NUM_STEPS", "CURRENT_INDEX", "DT",
]
