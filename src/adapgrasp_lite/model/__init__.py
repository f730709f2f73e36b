"""AdapGraspNet (DINO-style grasp detector) and its configuration presets."""
from .adapgrasp import AdapGraspNet, normalize_targets
from .config import PRESETS, ModelConfig

__all__ = ["AdapGraspNet", "ModelConfig", "PRESETS", "normalize_targets"]
