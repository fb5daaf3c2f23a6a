"""CNN+LSTM baseline: a randomly initialised ResNet18 per frame, an LSTM over the frames.

Written here because torchvision is not a dependency. Each sequence (one action, one
modality) is encoded on its own: frame features -> Linear -> LSTM -> last hidden state.
The reference code instead fed its "pinch" LSTM the two visual sequences and its "slide"
LSTM the two tactile ones; the paper's text (per action) is followed here.
"""

from __future__ import annotations

from einops import rearrange
from torch import Tensor, nn

from vtlog.models.attention import PIXEL_SCALE, BlockAttention, SequenceEncoder, check_frames
from vtlog.models.errors import ModelInputError
from vtlog.models.presets import InputGeometry, ModelSize


class BasicBlock(nn.Module):
    """The two 3x3 convolutions of a ResNet18 stage, with a projected shortcut when shapes change."""

    def __init__(self, in_channels: int, out_channels: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )

    def forward(self, x: Tensor) -> Tensor:
        """(N, C_in, H, W) -> (N, C_out, H/stride, W/stride)."""
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        result: Tensor = self.relu(out + self.shortcut(x))
        return result


class ResNet18(nn.Module):
    """ResNet18 feature extractor (no classifier): (N, C, H, W) -> (N, 8*width)."""

    def __init__(self, in_channels: int = 3, width: int = 64) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, width, 7, stride=2, padding=3, bias=False),
            nn.BatchNorm2d(width),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        stages: list[nn.Module] = []
        channels = width
        for i, out_channels in enumerate((width, 2 * width, 4 * width, 8 * width)):
            stride = 1 if i == 0 else 2
            stages += [BasicBlock(channels, out_channels, stride), BasicBlock(out_channels, out_channels, 1)]
            channels = out_channels
        self.stages = nn.Sequential(*stages)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.out_features = channels
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: Tensor) -> Tensor:
        """Global-average-pooled features of the last stage."""
        pooled: Tensor = self.pool(self.feature_map(x))
        return pooled.flatten(1)

    def feature_map(self, x: Tensor) -> Tensor:
        """The last stage's features (N, C, h, w), before pooling."""
        out: Tensor = self.stages(self.stem(x))
        return out


class CnnLstmEncoder(SequenceEncoder):
    """Frames (B, T, C, H, W) -> last LSTM hidden state (B, lstm_hidden)."""

    def __init__(
        self, geometry: InputGeometry, num_frames: int, size: ModelSize, in_channels: int = 3
    ) -> None:
        super().__init__()
        self.embed_dim = size.lstm_hidden
        self.geometry = geometry
        self.num_frames = num_frames
        self.in_channels = in_channels
        self.cnn = ResNet18(in_channels, size.cnn_width)
        self.to_lstm = nn.Linear(self.cnn.out_features, size.lstm_input)
        self.lstm = nn.LSTM(size.lstm_input, size.lstm_hidden, batch_first=True)

    def encode(self, frames: Tensor, *, return_attention: bool) -> tuple[Tensor, list[BlockAttention] | None]:
        """The last hidden state; a CNN+LSTM has no attention weights to return."""
        if return_attention:
            raise ModelInputError("the cnn_lstm family has no attention weights; use timesformer or vivit")
        check_frames(frames, self.geometry, self.in_channels, self.num_frames)
        b = frames.shape[0]
        features = self.cnn(rearrange(frames, "b t c h w -> (b t) c h w") * PIXEL_SCALE)
        sequence = rearrange(self.to_lstm(features), "(b t) f -> b t f", b=b)
        _, (hidden, _) = self.lstm(sequence)
        # hidden is (layers, B, H); the top layer's final state summarises the sequence.
        last: Tensor = hidden[-1]
        return last, None

    def encode_tokens(self, frames: Tensor) -> tuple[Tensor, Tensor]:
        """The last hidden state and the CNN's last feature map per frame (B, T, h, w, C)."""
        check_frames(frames, self.geometry, self.in_channels, self.num_frames)
        b = frames.shape[0]
        maps = self.cnn.feature_map(rearrange(frames, "b t c h w -> (b t) c h w") * PIXEL_SCALE)
        features = self.cnn.pool(maps).flatten(1)
        _, (hidden, _) = self.lstm(rearrange(self.to_lstm(features), "(b t) f -> b t f", b=b))
        return hidden[-1], rearrange(maps, "(b t) c h w -> b t h w c", b=b)
