"""The one configuration object of AdapGraspNet, with the `paper` and `cpu` presets.

Both presets build the same modules and run the same code path; they differ only in
sizes. `ModelConfig.to_dict()` is plain JSON and is what a checkpoint stores as
`model.config`; `ModelConfig.from_dict()` rebuilds it (unknown keys are an error).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace


@dataclass(frozen=True)
class ModelConfig:
    # input: images are resized to input_size = [H, W] by the dataset
    input_size: tuple = (240, 320)
    # backbone (written by hand, no pretrained weights)
    backbone: str = "small"                 # "small" (BasicBlock) | "resnet50" (Bottleneck)
    backbone_layers: tuple = (1, 1, 1, 1)   # blocks per stage
    backbone_widths: tuple = (16, 32, 64, 128)  # stage widths (before expansion)
    feature_strides: tuple = (16, 32)       # backbone levels used; 64 = an extra stride-2 conv on C5
    # transformer
    hidden_dim: int = 128
    nheads: int = 4
    enc_layers: int = 2
    dec_layers: int = 3
    dim_feedforward: int = 256
    dropout: float = 0.0
    attention: str = "dense"                # "dense" (nn.MultiheadAttention) | "deformable"
    n_points: int = 4                       # deformable sampling points per head and level
    num_queries: int = 100
    num_classes: int = 23
    # grasp noise queries (denoising); see adapgrasp_lite.denoising
    use_dn: bool = True
    dn_number: int = 100                    # DN queries per image (positive + negative), as DINO
    dn_label_noise_ratio: float = 0.5
    dn_box_noise_scale: float = 0.4
    dn_angle_deg: float = 30.0              # the paper; the official code uses 22.5
    dn_gaw_noise: float = 0.125
    # loss weights (DESIGN.md) and matcher costs
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    loss_cls: float = 3.0
    loss_box: float = 5.0
    loss_angle: float = 3.0
    loss_fgw: float = 10.0
    loss_gaw: float = 5.0
    cost_class: float = 3.0
    cost_box: float = 5.0
    cost_fgw: float = 10.0
    cost_gaw: float = 5.0
    cost_angle: float = 3.0
    # recipe levers (issue 18), off by default; see LEVERS
    cls_target: str = "onehot"              # "onehot" (focal loss) | "iou" (quality focal loss, GFL)
    qfl_beta: float = 2.0                   # QFL's modulating exponent |q - p|^beta
    enc_repeat: int = 1                     # one-to-many encoder matching: each GT repeated k times
    gaw_head: str = "regress"               # "regress" (L1 on GAW) | "levels" (4-way CE over GAW_LEVELS)

    def __post_init__(self):
        for name in ("input_size", "backbone_layers", "backbone_widths", "feature_strides"):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        if self.backbone not in ("small", "resnet50"):
            raise ValueError(f"ModelConfig.backbone must be 'small' or 'resnet50', got {self.backbone!r}")
        if self.attention not in ("dense", "deformable"):
            raise ValueError(f"ModelConfig.attention must be 'dense' or 'deformable', got {self.attention!r}")
        if len(self.input_size) != 2 or min(self.input_size) < 32:
            raise ValueError(f"ModelConfig.input_size must be [H, W] with H, W >= 32, got {list(self.input_size)}")
        if len(self.backbone_layers) != 4 or len(self.backbone_widths) != 4:
            raise ValueError("ModelConfig.backbone_layers and backbone_widths need 4 entries (stages C2..C5)")
        bad = [s for s in self.feature_strides if s not in (4, 8, 16, 32, 64)]
        if bad or list(self.feature_strides) != sorted(set(self.feature_strides)):
            raise ValueError(f"ModelConfig.feature_strides must be increasing values from 4, 8, 16, 32, 64; "
                             f"got {list(self.feature_strides)}")
        if self.hidden_dim % self.nheads or self.hidden_dim % 4:
            raise ValueError(f"ModelConfig.hidden_dim ({self.hidden_dim}) must divide by nheads ({self.nheads}) and 4")
        if self.num_queries < 1 or self.num_classes < 1:
            raise ValueError("ModelConfig.num_queries and num_classes must be >= 1")
        if self.cls_target not in ("onehot", "iou"):
            raise ValueError(f"ModelConfig.cls_target must be 'onehot' or 'iou', got {self.cls_target!r}")
        if int(self.enc_repeat) != self.enc_repeat or self.enc_repeat < 1:
            raise ValueError(f"ModelConfig.enc_repeat must be an integer >= 1, got {self.enc_repeat!r}")
        if self.gaw_head not in ("regress", "levels"):
            raise ValueError(f"ModelConfig.gaw_head must be 'regress' or 'levels', got {self.gaw_head!r}")

    @property
    def num_levels(self) -> int:
        return len(self.feature_strides)

    def to_dict(self) -> dict:
        """Plain JSON-able dict (tuples become lists). A lever (LEVERS) at its default is left out,
        so that the settings of runs made before the lever existed stay what they were."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()
                if not (k in LEVERS and v == LEVERS[k])}

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        """Inverse of `to_dict`; an unknown key is an error naming it."""
        if not isinstance(d, dict):
            raise TypeError(f"model config must be a dict, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown model config field(s): {', '.join(unknown)}")
        return cls(**d)

    @classmethod
    def preset(cls, name: str, **overrides) -> "ModelConfig":
        """The named preset (`cpu` or `paper`), with optional field overrides."""
        if name not in PRESETS:
            raise ValueError(f"unknown model preset {name!r}; choose one of {', '.join(PRESETS)}")
        return replace(PRESETS[name], **overrides)

    def replace(self, **overrides) -> "ModelConfig":
        return replace(self, **overrides)


# Training-recipe levers and their defaults (off): the loss changes of the recipe search of the
# chapter "Training on a CPU". None but gaw_head changes inference or the state dict.
#   cls_target="iou"  a matched query's class target is the detached rotated IoU of its grasp with its
#                     ground truth (input pixels, clamped to [0.01, 1]), and the class term is the quality
#                     focal loss BCE(logit, q) |q - sigmoid(logit)|^qfl_beta (Li et al., GFL, 2020)
#   enc_repeat=k      the encoder proposals are matched to each image's ground truth repeated k times, so
#                     up to k proposals learn each grasp (one-to-many, as H-DETR / Group-DETR; training only)
#   gaw_head="levels" GAW is a 4-way classification over `core.grasp.GAW_LEVELS` instead of an L1
#                     regression: each GAW head (decoder layers, encoder proposals) gives 4 logits, trained
#                     by cross-entropy against the label's level; the predicted GAW is the argmax level
#                     (`heads.GraspHeads`; its own weights `gaw_levels.*` in place of `gaw.*`)
LEVERS = {"cls_target": "onehot", "qfl_beta": 2.0, "enc_repeat": 1, "gaw_head": "regress"}


PRESETS = {
    # A GPU and the real dataset: DESIGN.md facts (DINO-4scale, ResNet-50, deformable attention).
    "paper": ModelConfig(
        input_size=(480, 640), backbone="resnet50", backbone_layers=(3, 4, 6, 3),
        backbone_widths=(64, 128, 256, 512), feature_strides=(8, 16, 32, 64),
        hidden_dim=256, nheads=8, enc_layers=6, dec_layers=6, dim_feedforward=2048, dropout=0.0,
        attention="deformable", n_points=4, num_queries=100, num_classes=23, dn_number=100,
    ),
    # Two CPU cores in minutes: a small ResNet, two levels, dense attention, 2 + 3 layers.
    "cpu": ModelConfig(
        input_size=(240, 320), backbone="small", backbone_layers=(1, 1, 1, 1),
        backbone_widths=(16, 32, 64, 128), feature_strides=(16, 32),
        hidden_dim=128, nheads=4, enc_layers=2, dec_layers=3, dim_feedforward=256, dropout=0.0,
        attention="dense", num_queries=100, num_classes=23, dn_number=100,
    ),
}
