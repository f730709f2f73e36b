"""ResNet backbones written by hand (torchvision is not available, and no weights are downloaded).

`ResNet(block, layers, widths)` follows He et al.: a 7x7 stride-2 stem and max-pool
(stride 4; the "small" kind uses two 3x3 stride-2 convolutions instead), then four stages C2..C5 at strides 4, 8, 16, 32. `Backbone` returns the
feature maps at the strides a config asks for; stride 64 is an extra 3x3 stride-2
convolution on C5, as DINO's fourth scale.
"""
from __future__ import annotations

import torch
from torch import nn


def _shortcut(cin: int, cout: int, stride: int):
    """The residual branch's projection (1x1 conv + BN) when the shape changes, else None (identity)."""
    if stride == 1 and cin == cout:
        return None
    return nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin: int, width: int, stride: int = 1):
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.down = _shortcut(cin, cout, stride)

    def forward(self, x):
        idt = x if self.down is None else self.down(x)
        y = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(self.bn2(self.conv2(y)) + idt)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, width: int, stride: int = 1):
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, cout, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(cout)
        self.down = _shortcut(cin, cout, stride)

    def forward(self, x):
        idt = x if self.down is None else self.down(x)
        y = torch.relu(self.bn1(self.conv1(x)))
        y = torch.relu(self.bn2(self.conv2(y)))
        return torch.relu(self.bn3(self.conv3(y)) + idt)


class ResNet(nn.Module):
    """Stages C2..C5; `forward` returns {stride: feature map (B, C, H/stride, W/stride)}."""

    def __init__(self, block, layers, widths, light_stem: bool = False):
        super().__init__()
        stem = widths[0]
        if light_stem:
            # two 3x3 stride-2 convolutions: the same stride 4 at a fraction of the cost of
            # 7x7 + max-pool on a CPU (max-pool alone was ~10% of the cpu preset's time)
            self.stem = nn.Sequential(nn.Conv2d(3, stem, 3, 2, 1, bias=False), nn.BatchNorm2d(stem),
                                      nn.ReLU(inplace=True), nn.Conv2d(stem, stem, 3, 2, 1, bias=False),
                                      nn.BatchNorm2d(stem), nn.ReLU(inplace=True))
        else:
            self.stem = nn.Sequential(nn.Conv2d(3, stem, 7, 2, 3, bias=False), nn.BatchNorm2d(stem),
                                      nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1))
        cin, stages, self.channels = stem, [], {}
        for i, (n, w) in enumerate(zip(layers, widths)):
            blocks = []
            for j in range(n):
                blocks.append(block(cin, w, stride=2 if (j == 0 and i > 0) else 1))
                cin = w * block.expansion
            stages.append(nn.Sequential(*blocks))
            self.channels[4 * 2 ** i] = cin
        self.stages = nn.ModuleList(stages)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x):
        out, x = {}, self.stem(x)
        for i, stage in enumerate(self.stages):
            x = stage(x)
            out[4 * 2 ** i] = x
        return out


class Backbone(nn.Module):
    """ResNet + image normalisation; returns a list of maps, one per requested stride.

    images: (B, 3, H, W) float in [0, 1] -> list of (B, C_l, ceil(H/s_l), ceil(W/s_l)).
    """

    MEAN = (0.485, 0.456, 0.406)
    STD = (0.229, 0.224, 0.225)

    def __init__(self, kind: str, layers, widths, strides):
        super().__init__()
        block = BasicBlock if kind == "small" else Bottleneck
        self.body = ResNet(block, layers, widths, light_stem=kind == "small")
        self.strides = tuple(strides)
        self.extra = None
        if 64 in self.strides:
            c5 = self.body.channels[32]
            self.extra = nn.Sequential(nn.Conv2d(c5, c5, 3, 2, 1, bias=False), nn.BatchNorm2d(c5),
                                       nn.ReLU(inplace=True))
            self.body.channels[64] = c5
        self.num_channels = [self.body.channels[s] for s in self.strides]
        self.register_buffer("mean", torch.tensor(self.MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(self.STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images):
        feats = self.body((images - self.mean) / self.std)
        if self.extra is not None:
            feats[64] = self.extra(feats[32])
        return [feats[s] for s in self.strides]
