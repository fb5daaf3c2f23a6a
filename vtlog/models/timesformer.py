"""TimeSformer encoder (Bertasius et al. 2021) with divided space-time attention.

Per block: temporal attention across the T frames at the same patch location, then spatial
attention across the N patches of the same frame (a copy of the CLS token joins every frame
and the per-frame CLS updates are averaged), then the MLP; each with a pre-norm residual.
The sequence embedding is the final CLS token.
"""

from __future__ import annotations

import torch
from einops import rearrange, repeat
from torch import Tensor, nn

from vtlog.models.attention import (
    BlockAttention,
    FeedForward,
    MultiHeadSelfAttention,
    PatchEmbedding,
    SequenceEncoder,
    check_frames,
    init_transformer_weights,
)
from vtlog.models.presets import InputGeometry, ModelSize


class DividedSpaceTimeBlock(nn.Module):
    """One TimeSformer block on patch tokens (B, T, N, D) and a CLS token (B, 1, D)."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.temporal_norm = nn.LayerNorm(dim)
        self.temporal_attn = MultiHeadSelfAttention(dim, num_heads)
        # Extra projection of the temporal branch, as in the official TimeSformer.
        self.temporal_fc = nn.Linear(dim, dim)
        self.spatial_norm = nn.LayerNorm(dim)
        self.spatial_attn = MultiHeadSelfAttention(dim, num_heads)
        self.mlp_norm = nn.LayerNorm(dim)
        self.mlp = FeedForward(dim, mlp_ratio)

    def temporal(self, x: Tensor, return_weights: bool = False) -> tuple[Tensor, Tensor | None]:
        """Residual temporal attention: each patch location attends over the frames."""
        b = x.shape[0]
        seq = rearrange(x, "b t n d -> (b n) t d")
        out, weights = self.temporal_attn(self.temporal_norm(seq), return_weights)
        out = rearrange(self.temporal_fc(out), "(b n) t d -> b t n d", b=b)
        if weights is not None:
            weights = rearrange(weights, "(b n) h q k -> b n h q k", b=b)
        return x + out, weights

    def spatial(
        self, x: Tensor, cls: Tensor, return_weights: bool = False
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """Residual spatial attention within each frame; the CLS token joins every frame."""
        b, t = x.shape[:2]
        frame_cls = repeat(cls, "b one d -> (b t) one d", t=t)
        seq = torch.cat([frame_cls, rearrange(x, "b t n d -> (b t) n d")], dim=1)
        out, weights = self.spatial_attn(self.spatial_norm(seq), return_weights)
        cls_update = rearrange(out[:, :1], "(b t) one d -> b t one d", b=b).mean(dim=1)
        patches_update = rearrange(out[:, 1:], "(b t) n d -> b t n d", b=b)
        if weights is not None:
            weights = rearrange(weights, "(b t) h q k -> b t h q k", b=b)
        return x + patches_update, cls + cls_update, weights

    def forward(
        self, x: Tensor, cls: Tensor, return_weights: bool = False
    ) -> tuple[Tensor, Tensor, BlockAttention | None]:
        """(B, T, N, D), (B, 1, D) -> updated tokens, updated CLS, weights if asked."""
        x, temporal_weights = self.temporal(x, return_weights)
        x, cls, spatial_weights = self.spatial(x, cls, return_weights)
        x = x + self.mlp(self.mlp_norm(x))
        cls = cls + self.mlp(self.mlp_norm(cls))
        attention = None
        if temporal_weights is not None and spatial_weights is not None:
            attention = BlockAttention(spatial=spatial_weights, temporal=temporal_weights)
        return x, cls, attention


class TimeSformerEncoder(SequenceEncoder):
    """Frames (B, T, C, H, W) -> CLS embedding (B, D) through divided space-time blocks."""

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
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, geometry.num_patches + 1, dim))
        self.time_embed = nn.Parameter(torch.zeros(1, num_frames, 1, dim))
        self.blocks = nn.ModuleList(
            DividedSpaceTimeBlock(dim, size.num_heads, size.mlp_ratio) for _ in range(size.depth)
        )
        self.norm = nn.LayerNorm(dim)
        init_transformer_weights(self)
        for p in (self.cls_token, self.pos_embed):
            nn.init.trunc_normal_(p, std=0.02)
        # Zero time embedding at start (official TimeSformer), so early training sees space first.

    def _run(self, frames: Tensor, return_attention: bool) -> tuple[Tensor, Tensor, list[BlockAttention]]:
        check_frames(frames, self.geometry, self.in_channels, self.num_frames)
        x = self.patch_embed(frames) + self.pos_embed[:, None, 1:] + self.time_embed
        cls = repeat(self.cls_token + self.pos_embed[:, :1], "one n d -> (b one) n d", b=frames.shape[0])
        attention: list[BlockAttention] = []
        for block in self.blocks:
            x, cls, weights = block(x, cls, return_attention)
            if weights is not None:
                attention.append(weights)
        return x, cls, attention

    def encode(self, frames: Tensor, *, return_attention: bool) -> tuple[Tensor, list[BlockAttention] | None]:
        """The CLS embedding and, if asked, every block's attention weights."""
        _, cls, attention = self._run(frames, return_attention)
        return self.norm(cls[:, 0]), (attention if return_attention else None)

    def encode_tokens(self, frames: Tensor) -> tuple[Tensor, Tensor]:
        """The CLS embedding and the normed output patch tokens (B, T, gh, gw, D)."""
        x, cls, _ = self._run(frames, False)
        gw, gh = self.geometry.grid
        return self.norm(cls[:, 0]), rearrange(self.norm(x), "b t (gh gw) d -> b t gh gw d", gh=gh, gw=gw)
