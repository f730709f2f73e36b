"""The three pixel-wise networks, each mapping an RGB image (B, 3, H, W) to five maps (B, 5, H, W).

Output channels, in order: quality, cos 2theta, sin 2theta, width, FGW (the "-M" extra head).
Every network ends in one 1 x 1-ish head per map, as the originals do. When the strides do not
divide the input size, the output is cropped (or edge-padded) at its bottom/right to the input
size: output pixel (i, j) stays aligned with input pixel (i, j), which resizing would break.

- `GGCNN`: Morrison et al. 2018, the original layer sizes (3 strided convs, 3 transposed convs).
- `GRConvNet`: Kumra et al. 2020 (GR-ConvNet v3 layout): 9x9 conv, two stride-2 convs, 5 residual
  blocks, transposed convs back up; `channels` is GR-ConvNet's `channel_size` (32 there).
- `TFGrasp`: a CPU-sized transformer encoder-decoder in the spirit of TF-Grasp (Wang et al. 2022):
  a conv stem, patch embedding, a transformer encoder over the patch tokens with 2-D sine position
  encoding, and a conv decoder that upsamples with skip connections from the stem. TF-Grasp uses a
  Swin (windowed, hierarchical) encoder; at CPU size a single global-attention stage over a few
  hundred tokens is cheaper and simpler, so we use that (written by hand: no torchvision here).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

N_MAPS = 5


def fit_to(x: torch.Tensor, size) -> torch.Tensor:
    """Crop (B, C, h, w) at the bottom/right, or pad it there by repeating the edge, to `size` (H, W).

    A fully convolutional net's output pixel (i, j) sits over input pixel (i, j) from the top-left
    corner on; a rounded-off stride leaves extra or missing pixels at the far edges only. (Resizing
    instead would shift the far side by several pixels, a shift no translation-equivariant net
    can learn to undo.)
    """
    h, w = int(size[0]), int(size[1])
    x = x[..., :h, :w]
    ph, pw = h - x.shape[-2], w - x.shape[-1]
    if ph > 0 or pw > 0:
        x = F.pad(x, (0, pw, 0, ph), mode="replicate")
    return x


class _Heads(nn.Module):
    """One conv per map (GG-CNN / GR-ConvNet's pos/cos/sin/width outputs, plus FGW)."""

    def __init__(self, channels: int, kernel_size: int = 1):
        super().__init__()
        self.heads = nn.ModuleList([nn.Conv2d(channels, 1, kernel_size) for _ in range(N_MAPS)])

    def forward(self, x, size):
        return fit_to(torch.cat([h(x) for h in self.heads], dim=1), size)


class GGCNN(nn.Module):
    """GG-CNN: conv 9/3, 5/2, 3/2 then transposed 3/2, 5/2, 9/3; filters 32-16-8-8-16-32."""

    def __init__(self, in_channels: int = 3, filters=(32, 16, 8, 8, 16, 32)):
        super().__init__()
        f = list(filters)
        self.body = nn.Sequential(
            nn.Conv2d(in_channels, f[0], 9, stride=3, padding=3), nn.ReLU(inplace=True),
            nn.Conv2d(f[0], f[1], 5, stride=2, padding=2), nn.ReLU(inplace=True),
            nn.Conv2d(f[1], f[2], 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.ConvTranspose2d(f[2], f[3], 3, stride=2, padding=1, output_padding=1), nn.ReLU(inplace=True),
            nn.ConvTranspose2d(f[3], f[4], 5, stride=2, padding=2, output_padding=1), nn.ReLU(inplace=True),
            nn.ConvTranspose2d(f[4], f[5], 9, stride=3, padding=3, output_padding=1), nn.ReLU(inplace=True),
        )
        self.heads = _Heads(f[5], kernel_size=2)

    def forward(self, x):
        return self.heads(self.body(x), x.shape[-2:])


class ResidualBlock(nn.Module):
    """conv3x3-BN-ReLU-conv3x3-BN plus the input (GR-ConvNet's block)."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        return self.bn2(self.conv2(y)) + x


def _conv_bn(cin, cout, k, s, p, transpose=False, output_padding=0):
    conv = (nn.ConvTranspose2d(cin, cout, k, stride=s, padding=p, output_padding=output_padding) if transpose
            else nn.Conv2d(cin, cout, k, stride=s, padding=p))
    return nn.Sequential(conv, nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class GRConvNet(nn.Module):
    """GR-ConvNet: down 9x9/1, 4x4/2, 4x4/2 (c, 2c, 4c), `n_res` residual blocks, transposed convs up."""

    def __init__(self, in_channels: int = 3, channels: int = 32, n_res: int = 5):
        super().__init__()
        c = channels
        self.down = nn.Sequential(_conv_bn(in_channels, c, 9, 1, 4), _conv_bn(c, 2 * c, 4, 2, 1),
                                  _conv_bn(2 * c, 4 * c, 4, 2, 1))
        self.res = nn.Sequential(*[ResidualBlock(4 * c) for _ in range(n_res)])
        self.up = nn.Sequential(_conv_bn(4 * c, 2 * c, 4, 2, 1, transpose=True, output_padding=1),
                                _conv_bn(2 * c, c, 4, 2, 2, transpose=True, output_padding=1),
                                nn.ConvTranspose2d(c, c, 9, stride=1, padding=4))
        self.heads = _Heads(c, kernel_size=2)

    def forward(self, x):
        return self.heads(self.up(self.res(self.down(x))), x.shape[-2:])


def sine_position_encoding(h: int, w: int, dim: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """2-D sine/cosine position encoding (DETR's), shape (h * w, dim); dim divisible by 4."""
    if dim % 4:
        raise ValueError(f"dim must be divisible by 4, got {dim}")
    n = dim // 4
    freq = 1.0 / (10000 ** (torch.arange(n, dtype=dtype, device=device) / n))
    ys = torch.arange(h, dtype=dtype, device=device)[:, None] * freq  # (h, n)
    xs = torch.arange(w, dtype=dtype, device=device)[:, None] * freq  # (w, n)
    py = torch.cat([ys.sin(), ys.cos()], dim=1)[:, None, :].expand(h, w, 2 * n)
    px = torch.cat([xs.sin(), xs.cos()], dim=1)[None, :, :].expand(h, w, 2 * n)
    return torch.cat([py, px], dim=2).reshape(h * w, dim)


class _Up(nn.Module):
    """Upsample x2, concatenate the skip feature, conv3x3-BN-ReLU twice."""

    def __init__(self, cin, cskip, cout):
        super().__init__()
        self.conv = nn.Sequential(_conv_bn(cin + cskip, cout, 3, 1, 1), _conv_bn(cout, cout, 3, 1, 1))

    def forward(self, x, skip):
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.conv(torch.cat([x, skip], dim=1))


class TFGrasp(nn.Module):
    """Conv stem (1/2, 1/4) -> patch embedding (1/4 * 1/patch) -> transformer encoder -> conv decoder.

    channels: stem widths (c at 1/2, 2c at 1/4); dim, depth, heads: the encoder; patch: patch size
    on the 1/4 feature map (tokens at 1/(4 * patch) of the input).
    """

    def __init__(self, in_channels: int = 3, channels: int = 16, dim: int = 64, depth: int = 2, heads: int = 4,
                 patch: int = 2, mlp_ratio: float = 2.0, dropout: float = 0.0):
        super().__init__()
        c = channels
        self.stem1 = _conv_bn(in_channels, c, 3, 2, 1)        # 1/2
        self.stem2 = _conv_bn(c, 2 * c, 3, 2, 1)              # 1/4
        self.patch = nn.Conv2d(2 * c, dim, patch, stride=patch)
        layer = nn.TransformerEncoderLayer(dim, heads, int(dim * mlp_ratio), dropout, batch_first=True,
                                           norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(dim)
        self.dim = dim
        self.up1 = _Up(dim, 2 * c, 2 * c)                     # 1/4
        self.up2 = _Up(2 * c, c, c)                           # 1/2
        self.up3 = _Up(c, in_channels, c)                     # 1/1
        self.heads = _Heads(c, kernel_size=1)

    def forward(self, x):
        s1 = self.stem1(x)
        s2 = self.stem2(s1)
        t = self.patch(s2)
        b, d, h, w = t.shape
        tokens = t.flatten(2).transpose(1, 2) + sine_position_encoding(h, w, d, device=x.device, dtype=x.dtype)[None]
        tokens = self.norm(self.encoder(tokens))
        t = tokens.transpose(1, 2).reshape(b, d, h, w)
        y = self.up3(self.up2(self.up1(t, s2), s1), x)
        return self.heads(y, x.shape[-2:])


def init_weights(module: nn.Module) -> None:
    """Xavier-uniform conv / linear weights, zero biases (GG-CNN's init; a fixed seed gives fixed weights)."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(m.weight, gain=1)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
