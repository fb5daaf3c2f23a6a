"""The fast inference path of a grasp-outcome model: embed once, score many thresholds.

`InferenceModel(model, precision)` computes what `model.embed` / `model.score_thresholds`
compute, faster, for inference only (no gradients, no attention maps):

- `precision="bf16"` keeps bf16 copies of the encoder weights and runs the encoders on bf16
  inputs (bf16 matrix units where the CPU has them), instead of autocast re-casting every
  weight on every call; the fusion layer and the threshold head stay fp32.
- ViViT runs a layout-aware forward: tokens are kept frame-major, (T, B, N, D), so both the
  spatial (per frame) and the temporal (per patch location) attention read q, k and v as
  strided 4-D views of one fused qkv projection, with no reshape copies; the two branches are
  projected back by two accumulating matmuls instead of a concatenation.
- Other families run their own modules (in bf16 copies where asked).

The weights are captured when the InferenceModel is built: build it after loading or
training, and again if the model's weights change. docs/performance.md has the measurements
behind each choice.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import weakref
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from vtlog.models.attention import PIXEL_SCALE, SequenceEncoder, check_frames
from vtlog.models.calibrated_rounding import SecondMoments, round_with_error_feedback
from vtlog.models.errors import ModelInputError
from vtlog.models.grasp_model import GraspOutcomeModel, pinch_and_slide
from vtlog.models.precision import Precision
from vtlog.models.vivit import FactorisedBlock, ViViTEncoder
from vtlog.runtime import torch_threads

PRECISIONS: tuple[Precision, ...] = ("fp32", "bf16")
_DTYPES: dict[Precision, torch.dtype] = {"fp32": torch.float32, "bf16": torch.bfloat16}


@dataclass
class _BlockMoments:
    """Second moments of the inputs of one block's four matmuls (see calibrated_rounding)."""

    qkv: SecondMoments
    proj: SecondMoments  # spatial | temporal attention outputs side by side (2D)
    fc1: SecondMoments
    fc2: SecondMoments

    @classmethod
    def empty(cls, block: FactorisedBlock) -> _BlockMoments:
        dim = block.attn.qkv_spatial.in_features
        hidden = block.mlp.fc1.out_features
        return cls(SecondMoments(dim), SecondMoments(2 * dim), SecondMoments(dim), SecondMoments(hidden))


class _FastViViTBlock:
    """One factorised ViViT block's weights, laid out for the frame-major forward."""

    def __init__(
        self, block: FactorisedBlock, dtype: torch.dtype, moments: _BlockMoments | None = None
    ) -> None:
        """`moments`: the block's recorded input moments; given (and `dtype` is not fp32), the
        matmul weights are rounded with error feedback instead of to the nearest value."""
        attn = block.attn
        dim = attn.qkv_spatial.in_features

        def cast(t: Tensor) -> Tensor:
            return t.detach().to(dtype).contiguous()

        def fp32(t: Tensor) -> Tensor:
            return t.detach().float().contiguous()

        self.dtype = dtype
        self.heads = attn.heads_per_branch
        # The residual stream and the layer norms stay fp32 (as under autocast); only the matmul
        # and attention inputs are rounded to `dtype`, so bf16 decisions track fp32 ones.
        self.attn_norm = (fp32(block.attn_norm.weight), fp32(block.attn_norm.bias), block.attn_norm.eps)
        # One matmul for both branches: rows [0, 3D) are spatial q,k,v, rows [3D, 6D) temporal.
        qkv = torch.cat([attn.qkv_spatial.weight, attn.qkv_temporal.weight])
        proj, fc1, fc2 = attn.proj.weight, block.mlp.fc1.weight, block.mlp.fc2.weight
        if moments is not None and dtype != torch.float32:

            def cast_weight(w: Tensor, m: SecondMoments) -> Tensor:
                return round_with_error_feedback(w, m.matrix(), dtype).contiguous()

            qkv_w, proj_w = cast_weight(qkv, moments.qkv), cast_weight(proj, moments.proj)
            fc1_w, fc2_w = cast_weight(fc1, moments.fc1), cast_weight(fc2, moments.fc2)
        else:
            qkv_w, proj_w, fc1_w, fc2_w = cast(qkv), cast(proj), cast(fc1), cast(fc2)
        self.qkv = qkv_w
        self.proj_spatial = proj_w[:, :dim].contiguous()
        self.proj_temporal_t = proj_w[:, dim:].contiguous().t()
        self.proj_bias = cast(attn.proj.bias)
        self.mlp_norm = (fp32(block.mlp_norm.weight), fp32(block.mlp_norm.bias), block.mlp_norm.eps)
        self.fc1 = (fc1_w, cast(block.mlp.fc1.bias))
        self.fc2 = (fc2_w, cast(block.mlp.fc2.bias))
        # For 8-frame temporal attention the explicit product beats the fused kernel in bf16.
        self.temporal_explicit = dtype == torch.bfloat16
        # On CPU in fp32 both attentions are faster written out (packed q, k, v; torch.softmax):
        # the flash kernel's per-(batch, head) set-up dominates at 8 and 100 tokens. Measured on
        # a 2-core AVX2 EPYC, paper-size ViViT: temporal 4.3 -> 1.0 ms, spatial 3.9 -> 3.0 ms a
        # block (docs/performance.md).
        self.explicit_fp32 = dtype == torch.float32
        # In bf16, oneDNN's linear with a GELU post-op (exact erf GELU on the fp32 accumulator)
        # saves the separate GELU pass over the MLP's widest activations.
        self.fused_gelu = dtype == torch.bfloat16 and _onednn_linear_gelu_works()

    def __call__(self, x: Tensor, moments: _BlockMoments | None = None) -> Tensor:
        """fp32 tokens (T, B, N, D) -> (T, B, N, D), contiguous in and out; `moments`, if given,
        accumulates the inputs of the four matmuls (for calibrated rounding)."""
        t, b, n, d = x.shape
        h = self.heads
        e = d // h
        w, bias, eps = self.attn_norm
        normed = F.layer_norm(x, (d,), w, bias, eps).to(self.dtype)
        if moments is not None:
            moments.qkv.add(normed)
        qkv = F.linear(normed, self.qkv).view(t, b, n, 2, 3, h, e)
        # Spatial: batch (T*B), tokens N; temporal: batch (B*N), tokens T. Both are plain views.
        s = qkv[:, :, :, 0].reshape(t * b, n, 3, h, e).permute(2, 0, 3, 1, 4)
        tq = qkv[:, :, :, 1].reshape(t, b * n, 3, h, e).permute(2, 1, 3, 0, 4)
        if self.explicit_fp32 and x.device.type == "cpu":
            spatial, temporal = _explicit_attention(s, e**-0.5), _explicit_attention(tq, e**-0.5)
        else:
            spatial, temporal = self._fused_attention(s, tq, e)
        # (T*B, h, N, e) -> (T*B*N, D) and (B*N, h, T, e) -> (T*B*N, D); copies only where the layout needs one.
        spatial_tokens = spatial.transpose(1, 2).reshape(t * b * n, d)
        temporal_tokens = temporal.permute(2, 0, 1, 3).reshape(t * b * n, d)
        if moments is not None:
            moments.proj.add(torch.cat([spatial_tokens, temporal_tokens], dim=-1))
        out = F.linear(spatial_tokens, self.proj_spatial, self.proj_bias)
        out.addmm_(temporal_tokens, self.proj_temporal_t)
        x = x.add_(out.view(t, b, n, d))  # x is this forward's own buffer (see _FastViViT)
        w, bias, eps = self.mlp_norm
        normed = F.layer_norm(x, (d,), w, bias, eps).to(self.dtype)
        if self.fused_gelu:
            hidden = _onednn_linear_gelu(normed.view(t * b * n, d), *self.fc1).view(t, b, n, -1)
        else:
            hidden = F.gelu(F.linear(normed, *self.fc1))
        if moments is not None:
            moments.fc1.add(normed)
            moments.fc2.add(hidden)
        return x.add_(F.linear(hidden, *self.fc2))

    def _fused_attention(self, s: Tensor, tq: Tensor, e: int) -> tuple[Tensor, Tensor]:
        """Spatial attention by the fused kernel; temporal by it too, or (bf16) written out."""
        spatial = F.scaled_dot_product_attention(s[0], s[1], s[2])
        if not self.temporal_explicit:
            return spatial, F.scaled_dot_product_attention(tq[0], tq[1], tq[2])
        # The 8x8 softmax written out, in fp32: torch.softmax over rows of 8 costs more than
        # the matmuls around it, and fp32 rounds less.
        packed = _packed(tq)
        scores = (packed[0] @ packed[1].transpose(-2, -1)).float().mul_(e**-0.5)
        weights = scores.sub_(scores.amax(dim=-1, keepdim=True)).exp_()
        weights = weights.div_(weights.sum(dim=-1, keepdim=True)).to(self.dtype)
        return spatial, weights @ packed[2]


def _packed(qkv: Tensor) -> Tensor:
    """Strided q, k, v (3, ...) gathered into one contiguous block: else each matmul copies its
    strided operand on its own."""
    packed = torch.empty(qkv.shape, dtype=qkv.dtype, device=qkv.device)
    packed.copy_(qkv)
    return packed


def _explicit_attention(qkv: Tensor, scale: float) -> Tensor:
    """softmax(q k^T * scale) v from strided q, k, v (3, batch, heads, tokens, e)."""
    packed = _packed(qkv)
    scores = (packed[0] @ packed[1].transpose(-2, -1)).mul_(scale)
    return torch.softmax(scores, dim=-1) @ packed[2]


def _onednn_linear_gelu(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """gelu(x @ weight.T + bias) in one oneDNN call (2-D bf16 x)."""
    out: Tensor = torch.ops.mkldnn._linear_pointwise(x, weight, bias, "gelu", [None], "none")
    return out


@functools.cache
def _onednn_linear_gelu_works() -> bool:
    """Whether this torch build has oneDNN's fused linear+GELU (a private op) and it computes
    what linear + GELU does; otherwise the fast path falls back to the two separate ops."""
    try:
        g = torch.Generator().manual_seed(0)
        x = torch.randn(16, 32, generator=g).bfloat16()
        weight = torch.randn(64, 32, generator=g).bfloat16()
        bias = torch.randn(64, generator=g).bfloat16()
        with torch.inference_mode():
            fused = _onednn_linear_gelu(x, weight, bias).float()
            plain = F.gelu(F.linear(x.float(), weight.float(), bias.float()))
        return bool(torch.allclose(fused, plain, rtol=2e-2, atol=2e-2))
    except (RuntimeError, AttributeError, NotImplementedError):
        return False


def _record_moments(encoder: ViViTEncoder, calibration: Sequence[Tensor]) -> list[_BlockMoments]:
    """Every block's matmul-input moments over an fp32 pass on the calibration frames."""
    reference = _FastViViT(encoder, torch.float32)
    moments = [_BlockMoments.empty(block) for block in encoder.blocks]  # type: ignore[arg-type]
    for frames in calibration:
        reference(frames, moments)
    return moments


class _FastViViT(nn.Module):
    """A ViViT encoder's inference forward on frame-major tokens; same function as `ViViTEncoder`."""

    def __init__(self, encoder: ViViTEncoder, dtype: torch.dtype, calibration: Sequence[Tensor] = ()) -> None:
        """`calibration`: frame batches (B, T, C, H, W) the encoder will see; given (and `dtype`
        is not fp32), the blocks' weights are rounded with error feedback on the inputs an fp32
        pass over them records (vtlog.models.calibrated_rounding), else to the nearest value."""
        super().__init__()
        self.dtype = dtype
        calibrate = bool(calibration) and dtype != torch.float32
        # Calibration on one thread: the rounding is discontinuous, so the last bits of its sums
        # must not depend on how many threads added them (replay workers run with fewer threads
        # than a single process, and must round alike).
        with torch_threads(1) if calibrate else contextlib.nullcontext():
            self._build(encoder, dtype, _record_moments(encoder, calibration) if calibrate else None)

    def _build(self, encoder: ViViTEncoder, dtype: torch.dtype, moments: list[_BlockMoments] | None) -> None:
        """The weights of the fast forward (blocks rounded with `moments` where given)."""
        self.geometry = encoder.geometry
        self.in_channels = encoder.in_channels
        self.num_frames = encoder.num_frames
        self.embed_dim = encoder.embed_dim
        conv = encoder.patch_embed.proj
        # The patch embedding as one matmul on gathered patches (cheaper than the strided conv):
        # conv(s x - m) + b = (s W)(x - m / s) + b. The centre is subtracted in fp32 while the
        # patches are gathered, before any rounding: rounding raw pixels to bf16 and cancelling
        # the centre in the bias would be the largest bf16 error of the whole forward.
        weight32 = conv.weight.detach().float()
        centre = encoder.patch_embed.pixel_mean.detach().float()
        self.patch_weight = (weight32.flatten(1) * PIXEL_SCALE).to(dtype)
        # Broadcast over the gathered patches (T, B, gh, gw, C, ph, pw).
        self.patch_centre = (centre / PIXEL_SCALE).view(1, 1, 1, 1, -1, 1, 1)
        self.patch_bias = None if conv.bias is None else conv.bias.detach().to(dtype)
        self.patch_size = (int(conv.kernel_size[0]), int(conv.kernel_size[1]))  # (ph, pw)
        # (1, 1, N, D) + (1, T, 1, D) -> frame-major (T, 1, N, D).
        self.position = (encoder.pos_embed + encoder.time_embed).detach().float().transpose(0, 1)
        self.blocks: list[_FastViViTBlock] = []
        for block in encoder.blocks:
            if not isinstance(block, FactorisedBlock):
                raise ModelInputError(
                    f"ViViT fast path expects factorised blocks, got {type(block).__name__}"
                )
            self.blocks.append(
                _FastViViTBlock(block, dtype, None if moments is None else moments[len(self.blocks)])
            )
        self.norm = (
            encoder.norm.weight.detach().float(),
            encoder.norm.bias.detach().float(),
            encoder.norm.eps,
        )

    def forward(self, frames: Tensor, moments: list[_BlockMoments] | None = None) -> Tensor:
        """(B, T, C, H, W) raw 0..255 pixels -> mean-pooled embedding (B, D) in fp32; `moments`
        (one per block), if given, accumulates every block's matmul inputs."""
        return self._normed(frames, moments).mean(dim=(0, 2))

    def encode_tokens(self, frames: Tensor) -> tuple[Tensor, Tensor]:
        """The mean-pooled embedding (B, D) and the normed tokens (B, T, gh, gw, D), fp32."""
        normed = self._normed(frames, None)
        gw, gh = self.geometry.grid
        t, b = normed.shape[:2]
        tokens = normed.view(t, b, gh, gw, self.embed_dim).transpose(0, 1)
        return normed.mean(dim=(0, 2)), tokens

    def _normed(self, frames: Tensor, moments: list[_BlockMoments] | None) -> Tensor:
        """The final layer-normed tokens, frame-major (T, B, N, D), fp32."""
        check_frames(frames, self.geometry, self.in_channels, self.num_frames)
        b, t, c, hh, ww = frames.shape
        d = self.embed_dim
        ph, pw = self.patch_size
        gh, gw = hh // ph, ww // pw
        # Frame-major patches (T, B, gh, gw, C, ph, pw) in one copy, so the tokens come out
        # (T, B, N, D) with no reorder later (N row-major over the grid, as PatchEmbedding).
        grid = frames.transpose(0, 1).reshape(t, b, c, gh, ph, gw, pw).permute(0, 1, 3, 5, 2, 4, 6)
        patches = torch.empty(grid.shape, dtype=self.dtype, device=frames.device)
        torch.sub(grid, self.patch_centre, out=patches)  # computed in fp32, rounded once
        tokens = F.linear(patches.view(t * b * gh * gw, c * ph * pw), self.patch_weight, self.patch_bias)
        x = tokens.view(t, b, gh * gw, d).float()  # the fp32 residual stream
        x.add_(self.position)
        for index, block in enumerate(self.blocks):
            x = block(x, None if moments is None else moments[index])
        w, bias, eps = self.norm
        return F.layer_norm(x, (d,), w, bias, eps)


class _CastEncoder(nn.Module):
    """An encoder (a copy, for bf16) that casts its input frames to the encoder's dtype."""

    def __init__(self, encoder: SequenceEncoder, dtype: torch.dtype) -> None:
        super().__init__()
        self.dtype = dtype
        self.encoder = encoder if dtype == torch.float32 else copy.deepcopy(encoder).to(dtype)

    def forward(self, frames: Tensor) -> Tensor:
        """(B, T, C, H, W) -> (B, D) in fp32."""
        out: Tensor = self.encoder(frames.to(self.dtype))
        return out.float()

    def encode_tokens(self, frames: Tensor) -> tuple[Tensor, Tensor]:
        """The embedding (B, D) and the encoder's per-place features (B, T, gh, gw, C), fp32."""
        embedding, tokens = self.encoder.encode_tokens(frames.to(self.dtype))  # type: ignore[operator]
        return embedding.float(), tokens.float()


def _fast_encoder(
    encoder: SequenceEncoder | None, dtype: torch.dtype, calibration: Sequence[Tensor] = ()
) -> nn.Module | None:
    if encoder is None:
        return None
    if isinstance(encoder, ViViTEncoder):
        return _FastViViT(encoder, dtype, calibration)
    return _CastEncoder(encoder, dtype)


def rounding_is_calibrated(family: str, precision: Precision, has_calibration: bool) -> bool:
    """Whether an InferenceModel rounds its weights with error feedback: bf16 ViViT encoders given
    calibration inputs (other families and fp32 keep their weights as they are or nearest-rounded)."""
    return has_calibration and precision != "fp32" and family == "vivit"


class InferenceModel:
    """Fast `embed` + `score_thresholds` of a GraspOutcomeModel, in fp32 or bf16 encoders.

    fp32 computes the model's function up to float rounding (same decisions); bf16 rounds the
    encoders to bf16 (weights and activations) and keeps the fusion and threshold head in fp32.
    The encoder weights are captured at construction.

    `calibration`: a few episodes' inputs, each (pinch_visual, pinch_tactile, slide_visual,
    slide_tactile) as `embed` takes them. With bf16, the ViViT encoders' weights are then
    rounded with error feedback on the inputs an fp32 pass over these episodes records
    (vtlog.models.calibrated_rounding): same speed, about 2.5x less bf16 error. Without it,
    and for other families, weights are rounded to the nearest bf16 value.
    """

    def __init__(
        self,
        model: GraspOutcomeModel,
        precision: Precision = "fp32",
        calibration: Sequence[tuple[Tensor | None, Tensor | None, Tensor | None, Tensor | None]] = (),
    ) -> None:
        if precision not in PRECISIONS:
            raise ModelInputError(f"unknown precision {precision!r}; use one of {', '.join(PRECISIONS)}")
        self.model = model
        self.precision: Precision = precision
        dtype = _DTYPES[precision]
        modality = model.spec.modality
        with torch.no_grad():
            visual = (
                [pinch_and_slide(modality, "visual", e[0], e[2]) for e in calibration]
                if model.visual_encoder
                else []
            )
            tactile = (
                [pinch_and_slide(modality, "tactile", e[1], e[3]) for e in calibration]
                if model.tactile_encoder
                else []
            )
            self.visual = _fast_encoder(model.visual_encoder, dtype, visual)
            self.tactile = _fast_encoder(model.tactile_encoder, dtype, tactile)
        self.calibrated = rounding_is_calibrated(model.spec.family, precision, bool(calibration))
        """Whether bf16 weights were rounded with error feedback on calibration inputs (ViViT only)."""
        self.parallel_encoders = precision == "bf16"
        """Run the visual and tactile encoders side by side, one thread each (CPU, bf16)."""
        self._pool: ThreadPoolExecutor | None = None

    def embed(
        self,
        pinch_visual: Tensor | None,
        pinch_tactile: Tensor | None,
        slide_visual: Tensor | None,
        slide_tactile: Tensor | None,
    ) -> Tensor:
        """Frames (B, T, 3, H, W) per sequence (None for an unused modality) -> fused (B, 40), fp32."""
        work: list[tuple[nn.Module, Tensor, bool]] = []
        for name, encoder, p, s in (
            ("visual", self.visual, pinch_visual, slide_visual),
            ("tactile", self.tactile, pinch_tactile, slide_tactile),
        ):
            if encoder is not None:
                # A concept model's tactile encoder also gives its tokens, for the contact head.
                tokens = name == "tactile" and self.model.contact_head is not None
                work.append((encoder, pinch_and_slide(self.model.spec.modality, name, p, s), tokens))
        threads = torch.get_num_threads()
        if self.parallel_encoders and len(work) == 2 and threads >= 2 and self._device_type() == "cpu":
            # bf16 encoders are bound by their many small element-wise ops, which split poorly
            # over threads: the two encoders side by side, one thread each, finish sooner
            # (fp32 is matmul-bound and better served by intra-op threads).
            with torch_threads(1):
                other = self._helper().submit(self._encode, *work[1])
                encoded = [self._encode(*work[0]), other.result()]
        else:
            encoded = [self._encode(encoder, frames, tokens) for encoder, frames, tokens in work]
        embeddings = [embedding for embedding, _ in encoded]
        contact = next((tokens for _, tokens in encoded if tokens is not None), None)
        pinch = [emb[: emb.shape[0] // 2] for emb in embeddings]
        slide = [emb[emb.shape[0] // 2 :] for emb in embeddings]
        with torch.inference_mode():
            fused = self.model.head.fuse(pinch + slide)
            logits = None if contact is None else self.model.contact_logits(contact)
            return self.model.grasp_embedding(fused, logits)

    def _encode(
        self, encoder: nn.Module, frames: Tensor, tokens: bool = False
    ) -> tuple[Tensor, Tensor | None]:
        # Thread-local modes, so set here (this may run on the helper thread). Our own dtypes
        # decide the precision: an enclosing autocast would only add casts.
        with torch.inference_mode(), torch.autocast(device_type=self._device_type(), enabled=False):
            if tokens:
                embedding, per_place = encoder.encode_tokens(frames)  # type: ignore[operator]
                return embedding, per_place
            out: Tensor = encoder(frames)
            return out, None

    def _helper(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vtlog-encoder")
        return self._pool

    def score_thresholds(self, fused: Tensor, thresholds: Tensor) -> Tensor:
        """Fused (B, 40) and thresholds (B, K) or (K,) -> logits (B, K, 3), fp32, one head call."""
        with torch.inference_mode():
            return self.model.score_thresholds(fused.float(), thresholds)

    def _device_type(self) -> str:
        return next(self.model.parameters()).device.type


_CacheKey = tuple[Precision, bool]
_CACHE: weakref.WeakKeyDictionary[GraspOutcomeModel, dict[_CacheKey, tuple[tuple[int, ...], InferenceModel]]]
_CACHE = weakref.WeakKeyDictionary()


def _weights_state(model: GraspOutcomeModel) -> tuple[int, ...]:
    # In-place updates (optimiser steps, load_state_dict) bump a tensor's version counter.
    return tuple(v for p in model.parameters() for v in (p.data_ptr(), p._version))


def inference_model(
    model: GraspOutcomeModel,
    precision: Precision = "fp32",
    calibration: Sequence[tuple[Tensor | None, Tensor | None, Tensor | None, Tensor | None]] = (),
) -> InferenceModel:
    """The InferenceModel of `model` at `precision`, reused while the model's weights are unchanged.
    A calibrated bf16 one (see InferenceModel) is kept apart from a plain one; the calibration
    inputs of its first call are the ones used while it is reused."""
    state = _weights_state(model)
    per_model = _CACHE.setdefault(model, {})
    key: _CacheKey = (precision, bool(calibration) and precision != "fp32")
    cached = per_model.get(key)
    if cached is None or cached[0] != state:
        cached = (state, InferenceModel(model, precision, calibration))
        per_model[key] = cached
    return cached[1]
