"""AdapGraspNet (DINO-style grasp detector) and its configuration presets."""
from adapgrasp_lite.models.adapgrasp.network import AdapGraspNet, normalize_targets
from adapgrasp_lite.models.adapgrasp.config import PRESETS, ModelConfig

__all__ = ["AdapGraspNet", "ModelConfig", "PRESETS", "normalize_targets"]
