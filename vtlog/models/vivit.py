"""ViViT encoder with factorised dot-product attention (Arnab et al. 2021, model 4).

Per block, half of the heads attend spatially (across the N patches of a frame) and the
other half temporally (across the T frames at one patch location), in parallel on the same
normalised input; their outputs are concatenated and projected back to D. No CLS token: the
sequence embedding is the mean over all T*N patch tokens after the final norm.

Like the reference code, each half has its own qkv projection producing D channels (so a
head has 2D/heads channels) and the projection maps 2D -> D. Unlike the reference, a learned
time embedding is added: without it the mean-pooled output cannot depend on frame order.
"""

from __future__ import annotations

import torch
from einops import rearrange
from torch import Tensor, nn

from vtlog.models.attention import (
    BlockAttention,
    FeedForward,
    PatchEmbedding,
    SequenceEncoder,
    attend,
    check_frames,
    init_transformer_weights,
)
from vtlog.models.errors import ModelInputError
from vtlog.models.presets import InputGeometry, ModelSize


class FactorisedDotProductAttention(nn.Module):
    """Half the heads over space, half over time, outputs concatenated and projected to D."""

    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        if num_heads % 2 or dim % (num_heads // 2):
            raise ModelInputError(
                f"factorised attention needs an even head count dividing {dim}, got {num_heads}"
            )
        self.heads_per_branch = num_heads // 2
        self.qkv_spatial = nn.Linear(dim, 3 * dim, bias=False)
        self.qkv_temporal = nn.Linear(dim, 3 * dim, bias=False)
        self.proj = nn.Linear(2 * dim, dim)

    def forward(self, x: Tensor, return_weights: bool = False) -> tuple[Tensor, BlockAttention | None]:
        """(B, T, N, D) -> (B, T, N, D) and, if asked, the spatial and temporal weights."""
        h = self.heads_per_branch
        qs, ks, vs = rearrange(self.qkv_spatial(x), "b t n (three h e) -> three b t h n e", three=3, h=h)
        spatial, spatial_weights = attend(qs, ks, vs, return_weights=return_weights)
        spatial = rearrange(spatial, "b t h n e -> b t n (h e)")
        qt, kt, vt = rearrange(self.qkv_temporal(x), "b t n (three h e) -> three b n h t e", three=3, h=h)
        temporal, temporal_weights = attend(qt, kt, vt, return_weights=return_weights)
        temporal = rearrange(temporal, "b n h t e -> b t n (h e)")
        out = self.proj(torch.cat([spatial, temporal], dim=-1))
        attention = None
        if spatial_weights is not None and temporal_weights is not None:
            attention = BlockAttention(spatial=spatial_weights, temporal=temporal_weights)
        return out, attention


class FactorisedBlock(nn.Module):
    """Pre-norm residual factorised attention, then a pre-norm residual MLP."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.attn_norm = nn.LayerNorm(dim)
        self.attn = FactorisedDotProductAttention(dim, num_heads)
        self.mlp_norm = nn.LayerNorm(dim)
        self.mlp = FeedForward(dim, mlp_ratio)

    def forward(self, x: Tensor, return_weights: bool = False) -> tuple[Tensor, BlockAttention | None]:
        """(B, T, N, D) -> (B, T, N, D) and the block's weights if asked."""
        out, attention = self.attn(self.attn_norm(x), return_weights)
        x = x + out
        return x + self.mlp(self.mlp_norm(x)), attention


class ViViTEncoder(SequenceEncoder):
    """Frames (B, T, C, H, W) -> mean-pooled embedding (B, D) through factorised blocks."""

    def __init__(
        self, geometry: InputGeometry, num_frames: int, size: ModelSize, in_channels: int = 3
    ) -> None:
        super().__init__()
        dim = size.embed_dim
        self.embed_dim = dim
        self.geometry = geometry
        self.num_frames = num_frames
        self.in_channels = in_channels
        self.patch_embed = PatchEmbedding(geometry, dim, in_channels)
        self.pos_embed = nn.Parameter(torch.zeros(1, 1, geometry.num_patches, dim))
        self.time_embed = nn.Parameter(torch.zeros(1, num_frames, 1, dim))
        self.blocks = nn.ModuleList(
            FactorisedBlock(dim, size.num_heads, size.mlp_ratio) for _ in range(size.depth)
        )
        self.norm = nn.LayerNorm(dim)
        init_transformer_weights(self)
        for p in (self.pos_embed, self.time_embed):
            nn.init.trunc_normal_(p, std=0.02)

    def _tokens(self, frames: Tensor, return_attention: bool) -> tuple[Tensor, list[BlockAttention]]:
        check_frames(frames, self.geometry, self.in_channels, self.num_frames)
        x = self.patch_embed(frames) + self.pos_embed + self.time_embed
        attention: list[BlockAttention] = []
        for block in self.blocks:
            x, weights = block(x, return_attention)
            if weights is not None:
                attention.append(weights)
        return self.norm(x), attention

    def encode(self, frames: Tensor, *, return_attention: bool) -> tuple[Tensor, list[BlockAttention] | None]:
        """The mean-pooled embedding and, if asked, every block's attention weights."""
        tokens, attention = self._tokens(frames, return_attention)
        return tokens.mean(dim=(1, 2)), (attention if return_attention else None)

    def encode_tokens(self, frames: Tensor) -> tuple[Tensor, Tensor]:
        """The mean-pooled embedding and the normed output tokens (B, T, gh, gw, D)."""
        tokens, _ = self._tokens(frames, False)
        gw, gh = self.geometry.grid
        return tokens.mean(dim=(1, 2)), rearrange(tokens, "b t (gh gw) d -> b t gh gw d", gh=gh, gw=gw)
