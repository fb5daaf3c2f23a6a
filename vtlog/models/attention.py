"""Building blocks shared by the transformer encoders: patch embedding, attention, MLP.

Attention runs through `torch.nn.functional.scaled_dot_product_attention` unless the caller
asks for the weights; then the same product is computed explicitly so the weights can be
returned (for attention rollout). Both paths give the same outputs up to float rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812
from einops import rearrange
from torch import Tensor, nn

from vtlog.models.errors import ModelInputError
from vtlog.models.presets import InputGeometry

# The reference feeds raw 0..255 pixels; scaling to 0..1 inside the model is a fixed rescale of
# the patch projection (same function class) that keeps activations in a trainable range.
PIXEL_SCALE = 1.0 / 255.0
DEFAULT_PIXEL_MEAN = 0.5
"""A fresh transformer's per-channel input centre (0..1 units) until training sets the data's."""


@dataclass(frozen=True)
class BlockAttention:
    """Softmax attention weights of one encoder block.

    TimeSformer: `temporal` is (B, N, heads, T, T) (patch location n attends across frames),
    `spatial` is (B, T, heads, 1+N, 1+N) (token 0 is the CLS token, then the N patches).
    ViViT: `spatial` is (B, T, heads/2, N, N), `temporal` is (B, N, heads/2, T, T).
    """

    spatial: Tensor
    temporal: Tensor


def attend(q: Tensor, k: Tensor, v: Tensor, *, return_weights: bool) -> tuple[Tensor, Tensor | None]:
    """Scaled dot-product attention over (..., heads, tokens, head_dim); weights only on request."""
    if not return_weights:
        # The fused CPU kernel only takes 4-D (batch, heads, tokens, dim); 5-D falls back to the slow math path.
        lead = q.shape[:-3]
        out = F.scaled_dot_product_attention(q.flatten(0, -4), k.flatten(0, -4), v.flatten(0, -4))
        return out.reshape(*lead, *out.shape[-3:]), None
    scale = q.shape[-1] ** -0.5
    weights = torch.softmax((q @ k.transpose(-2, -1)) * scale, dim=-1)
    return weights @ v, weights


class MultiHeadSelfAttention(nn.Module):
    """Plain multi-head self-attention over (batch, tokens, dim)."""

    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        if dim % num_heads:
            raise ModelInputError(f"embedding size {dim} is not divisible by {num_heads} heads")
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, 3 * dim, bias=False)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor, return_weights: bool = False) -> tuple[Tensor, Tensor | None]:
        """(B, N, D) -> (B, N, D) and, if asked, weights (B, heads, N, N)."""
        q, k, v = rearrange(self.qkv(x), "b n (three h e) -> three b h n e", three=3, h=self.num_heads)
        out, weights = attend(q, k, v, return_weights=return_weights)
        return self.proj(rearrange(out, "b h n e -> b n (h e)")), weights


class FeedForward(nn.Module):
    """The transformer MLP: Linear -> GELU -> Linear."""

    def __init__(self, dim: int, mlp_ratio: float) -> None:
        super().__init__()
        hidden = int(dim * mlp_ratio)
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: Tensor) -> Tensor:
        """(..., D) -> (..., D)."""
        out: Tensor = self.fc2(F.gelu(self.fc1(x)))
        return out


class PatchEmbedding(nn.Module):
    """Non-overlapping (possibly non-square) patches of every frame projected to D."""

    pixel_mean: Tensor

    def __init__(self, geometry: InputGeometry, dim: int, in_channels: int = 3) -> None:
        super().__init__()
        self.geometry = geometry
        self.in_channels = in_channels
        pw, ph = geometry.patch_size
        # Conv2d kernels are (height, width); the geometry is (width, height).
        self.proj = nn.Conv2d(in_channels, dim, kernel_size=(ph, pw), stride=(ph, pw))
        # Pixels are centred per channel before the projection (training sets the training
        # frames' mean, see `set_pixel_mean`). The same function class as uncentred input (the
        # projection's bias absorbs it), but uncentred all-positive pixels give every patch
        # token one shared offset that Adam grows step after step (all kernel weights move
        # with one sign) until layer-normed tokens, hence attention, no longer tell patches
        # apart: a tiny model's attention stayed uniform on GelSight frames (mean pixel ~0.67).
        self.register_buffer("pixel_mean", torch.full((in_channels,), DEFAULT_PIXEL_MEAN))
        self.fold_scaling = False
        """Scale and centre through the kernel and bias instead of the pixels (the same function,
        without two passes over every input pixel; a model of input version 2 and later: earlier
        checkpoints keep their exact arithmetic)."""

    def set_pixel_mean(self, mean: Tensor) -> None:
        """Centre inputs on `mean` (per channel, 0..1 units) from now on."""
        if mean.shape != (self.in_channels,):
            raise ModelInputError(f"pixel mean must have {self.in_channels} values, got {tuple(mean.shape)}")
        self.pixel_mean.copy_(mean.to(self.pixel_mean.dtype))

    def forward(self, frames: Tensor) -> Tensor:
        """(B, T, C, H, W) raw 0..255 pixels -> (B, T, N, D) with N = patches per frame."""
        check_frames(frames, self.geometry, self.in_channels, None)
        b = frames.shape[0]
        if self.fold_scaling:
            # conv(s x - m) = (s W) x + (b - sum_c m_c sum_k W_ck)
            weight = self.proj.weight * PIXEL_SCALE
            assert self.proj.bias is not None  # the projection is built with one
            bias = self.proj.bias - torch.einsum(
                "ochw,c->o", self.proj.weight, self.pixel_mean.to(weight.dtype)
            )
            x = F.conv2d(
                rearrange(frames, "b t c h w -> (b t) c h w"), weight.to(frames.dtype), bias.to(frames.dtype),
                stride=self.proj.stride,
            )  # fmt: skip
        else:
            centre = self.pixel_mean.to(frames.dtype).view(1, -1, 1, 1)
            x = self.proj(rearrange(frames, "b t c h w -> (b t) c h w") * PIXEL_SCALE - centre)
        tokens: Tensor = rearrange(x, "(b t) d gh gw -> b t (gh gw) d", b=b)
        return tokens


def check_frames(frames: Tensor, geometry: InputGeometry, channels: int, num_frames: int | None) -> None:
    """Raise ModelInputError unless frames are (B, T, C, H, W) of the geometry (and frame count)."""
    w, h = geometry.image_size
    if frames.ndim != 5 or frames.shape[2] != channels or frames.shape[3] != h or frames.shape[4] != w:
        raise ModelInputError(
            f"expected frames shaped (B, T, {channels}, {h}, {w}) for {w}x{h} (W x H) images, "
            f"got {tuple(frames.shape)}"
        )
    if num_frames is not None and frames.shape[1] != num_frames:
        raise ModelInputError(f"expected {num_frames} frames per sequence, got {frames.shape[1]}")


def init_transformer_weights(module: nn.Module) -> None:
    """Truncated-normal(0.02) Linear weights, zero biases, unit LayerNorm, as in ViT/TimeSformer."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


class SequenceEncoder(nn.Module):
    """Base of the per-modality encoders: (B, T, C, H, W) frames -> (B, D) sequence embedding."""

    embed_dim: int
    geometry: InputGeometry
    num_frames: int

    def forward(self, frames: Tensor) -> Tensor:
        """The sequence embedding (B, D)."""
        embedding, _ = self.encode(frames, return_attention=False)
        return embedding

    def forward_with_attention(self, frames: Tensor) -> tuple[Tensor, list[BlockAttention]]:
        """The sequence embedding and the attention weights of every block, first block first."""
        embedding, attention = self.encode(frames, return_attention=True)
        assert attention is not None  # encode() returns weights when asked
        return embedding, attention

    def encode(self, frames: Tensor, *, return_attention: bool) -> tuple[Tensor, list[BlockAttention] | None]:
        """Subclasses implement the encoder here."""
        raise NotImplementedError

    def encode_tokens(self, frames: Tensor) -> tuple[Tensor, Tensor]:
        """The sequence embedding (B, D) and the encoder's last per-place features, (B, T, gh, gw, C):
        a transformer's final patch tokens on its patch grid, a CNN's last feature map (what a
        per-patch read-out such as the contact head reads)."""
        raise NotImplementedError
