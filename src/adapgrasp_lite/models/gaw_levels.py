"""GAW as one of its 4 levels (the `gaw_head="levels"` lever of AdapGraspNet): the level table
as a tensor, the level index of a label, and the loss and matching cost on 4 level logits.

The labels' GAW is the mean of the annotators' scores snapped to one of `core.grasp.GAW_LEVELS`
(0.125, 0.375, 0.625, 0.875), so a label is a class of 4; the model then gives 4 logits per
query instead of one regressed value.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from adapgrasp_lite.core import grasp as grasp_mod

NUM_LEVELS = len(grasp_mod.GAW_LEVELS)


def gaw_levels(like: torch.Tensor) -> torch.Tensor:
    """`core.grasp.GAW_LEVELS` (4,) in the dtype and on the device of `like` (exact in float32)."""
    return torch.as_tensor(grasp_mod.GAW_LEVELS, dtype=like.dtype, device=like.device)


def level_index(gaw: torch.Tensor) -> torch.Tensor:
    """Index (int64, same shape as `gaw`) of the nearest GAW level to each value.

    A label snapped to a level is its own nearest level; only a value exactly midway between two
    (such as the uniform GAW 0.5 of `--no-fgw-gaw`, which `train` refuses with this lever) would tie."""
    return (gaw[..., None] - gaw_levels(gaw)).abs().argmin(-1)


def level_ce(gaw_logits: torch.Tensor, gaw_target: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of each matched query: gaw_logits (P, 4), gaw_target (P,) GAW values -> (P,),
    -log softmax(gaw_logits)[level_index(gaw_target)]."""
    return F.cross_entropy(gaw_logits, level_index(gaw_target), reduction="none")


def level_cost(gaw_logits: torch.Tensor, gaw_target: torch.Tensor) -> torch.Tensor:
    """Matching cost gaw_logits (Q, 4), gaw_target (K,) GAW values -> (Q, K):
    1 - softmax(gaw_logits)[q, level_index(gaw_target[k])], in [0, 1]."""
    return 1.0 - gaw_logits.softmax(-1)[:, level_index(gaw_target)]


def level_values(gaw_logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(argmax level value, softmax expectation over the levels) of logits (..., 4), each (...)."""
    lv = gaw_levels(gaw_logits)
    return lv[gaw_logits.argmax(-1)], gaw_logits.softmax(-1) @ lv
