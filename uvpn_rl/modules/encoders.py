"""Observation encoders: an MLP for state vectors; for pixels a small conv net, spatial-softmax keypoints and a
ResNet-18 trunk.

Every encoder maps ``[*B, *obs_shape] -> [*B, out_dim]`` for any number of leading batch dimensions.
Pixel encoders accept uint8 images (scaled to ``[0, 1]`` inside) or float images already in ``[0, 1]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .._config import Choice

__all__ = ["Encoder", "MLPEncoder", "ConvEncoder", "KeypointEncoder", "ResNet18Encoder", "AddCoords", "PairFusion",
           "PairEncoder", "EnsembleEncoder", "make_encoder", "resolve_encoder", "resolve_pair_fusion",
           "ENCODER_KINDS"]


def _check_trailing(x: torch.Tensor, shape: tuple[int, ...], name: str) -> None:
    if x.dim() < len(shape) or tuple(x.shape[x.dim() - len(shape):]) != tuple(shape):
        raise ValueError(f"{name} expects inputs of shape [*B, {', '.join(map(str, shape))}], got {tuple(x.shape)}")


def _to_float_image(x: torch.Tensor) -> torch.Tensor:
    if x.dtype == torch.uint8:
        return x.float().div_(255.0)
    if not torch.is_floating_point(x):
        raise TypeError(f"pixel encoders take uint8 or floating images, got dtype {x.dtype}")
    return x


class MLPEncoder(nn.Module):
    """Multi-layer perceptron for state observations: ``[*B, in_dim] -> [*B, out_dim]``.

    Args:
        in_dim: size of the observation vector.
        out_dim: size of the output (embedding or features).
        hidden: widths of the hidden layers, default ``(256, 256)``.
        activation: activation class placed after every hidden layer (default ``nn.ReLU``).
        layer_norm: add a LayerNorm after every hidden linear layer.
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: Sequence[int] = (256, 256), *,
                 activation: type[nn.Module] = nn.ReLU, layer_norm: bool = False):
        super().__init__()
        if int(in_dim) <= 0 or int(out_dim) <= 0:
            raise ValueError(f"MLPEncoder needs positive in_dim and out_dim, got in_dim={in_dim}, out_dim={out_dim}")
        self.in_dim, self.out_dim = int(in_dim), int(out_dim)
        layers: list[nn.Module] = []
        d = self.in_dim
        for h in hidden:
            layers.append(nn.Linear(d, int(h)))
            if layer_norm:
                layers.append(nn.LayerNorm(int(h)))
            layers.append(activation())
            d = int(h)
        layers.append(nn.Linear(d, self.out_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _check_trailing(x, (self.in_dim,), "MLPEncoder")
        return self.net(x.float() if not torch.is_floating_point(x) else x)


class _ImageEncoder(nn.Module):
    """Flattens leading batch dims, runs ``self.trunk`` on ``[N, C, H, W]`` and restores them."""

    in_channels: int

    def _trunk(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, C, H, W]`` uint8 or float -> the float image the trunk takes."""
        return _to_float_image(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() < 3 or x.shape[-3] != self.in_channels:
            raise ValueError(f"{type(self).__name__} expects images [*B, {self.in_channels}, H, W], got "
                             f"{tuple(x.shape)}")
        lead = x.shape[:-3]
        y = self._trunk(self._prepare(x.reshape(-1, *x.shape[-3:])))
        return y.reshape(*lead, y.shape[-1])


def _average_pool(x: torch.Tensor, d: int) -> torch.Tensor:
    """``d x d`` average pooling of ``[N, C, H, W]`` images (uint8 scaled to [0, 1], or float) as strided sums:
    rows first, converting to float on the way, so a uint8 frame is never converted at full resolution. The same
    figures as ``avg_pool2d(x.float() / 255, d)`` (to float rounding), about 6x faster on CPU (512 frames of
    3x64x64: 3.3 ms against 19.6 ms on 2 cores)."""
    if x.dtype != torch.uint8 and not torch.is_floating_point(x):
        raise TypeError(f"pixel encoders take uint8 or floating images, got dtype {x.dtype}")
    rows = x[..., 0::d, :].float() if x.dtype == torch.uint8 else x[..., 0::d, :].clone()
    for i in range(1, d):
        rows += x[..., i::d, :]
    out = rows[..., 0::d].clone()
    for j in range(1, d):
        out += rows[..., j::d]
    return out.mul_(1.0 / (d * d * (255.0 if x.dtype == torch.uint8 else 1.0)))


def _pooled_image(x: torch.Tensor, image_size: int, downsample: int, name: str) -> torch.Tensor:
    """``[N, C, image_size, image_size]`` uint8 or float -> float in [0, 1], average-pooled by ``downsample``."""
    if x.shape[-1] != image_size or x.shape[-2] != image_size:
        raise ValueError(f"{name} was built for {image_size}x{image_size} images, got {tuple(x.shape[-2:])}")
    if downsample == 1:
        return _to_float_image(x)
    return _average_pool(x, downsample)


class ConvEncoder(_ImageEncoder):
    """Small conv encoder, the CPU default for pixels: an average-pool, four 3x3 stride-2 convs, a linear layer.

    ``[*B, C, image_size, image_size]`` (uint8 or float in [0, 1]) ``-> [*B, out_dim]``.

    The frames are first average-pooled by ``downsample`` (default 2: a 64x64 frame is seen at 32x32), as strided
    sums on the uint8 frame (:func:`_average_pool`, 6x faster than ``avg_pool2d`` after a full-size float copy).
    Pooling keeps sub-pixel positions as intensities and cuts the conv cost by ``downsample**2``: on 2 CPU cores a
    value distillation step at batch 256 runs about 4x faster than at full resolution. ``downsample=1`` is the full
    resolution. The convs run in the ``channels_last`` layout at full resolution (faster there with oneDNN).

    Args:
        out_dim: output size.
        in_channels: image channels (default 3).
        image_size: input height and width (default 64); used to size the final linear layer.
        channels: conv widths (default ``(16, 32, 32, 32)``; a 32x32 input ends as 32 x 2 x 2).
        downsample: average-pool factor applied to the input first (default 2; must divide ``image_size``).
        coord_conv: append two coordinate channels after pooling (CoordConv, Liu et al. 2018; default False). Plain
            convs are poor at telling *where* a small object is, the one thing that differs between maze frames.
    """

    def __init__(self, out_dim: int, in_channels: int = 3, image_size: int = 64,
                 channels: Sequence[int] = (16, 32, 32, 32), downsample: int = 2, coord_conv: bool = False):
        super().__init__()
        self.in_channels, self.out_dim, self.image_size = int(in_channels), int(out_dim), int(image_size)
        self.coords = AddCoords() if coord_conv else None
        self.downsample = int(downsample)
        if self.downsample < 1 or self.image_size % self.downsample:
            raise ValueError(f"ConvEncoder downsample must be >= 1 and divide image_size={self.image_size}, "
                             f"got {downsample!r}")
        layers: list[nn.Module] = []
        c, s = self.in_channels + (2 if coord_conv else 0), self.image_size // self.downsample
        for ch in channels:
            layers += [nn.Conv2d(c, int(ch), 3, stride=2, padding=1), nn.ReLU()]
            c, s = int(ch), (s + 1) // 2
        self.convs = nn.Sequential(*layers)
        self.head = nn.Linear(c * s * s, self.out_dim)
        self._channels_last = self.downsample == 1

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        return _pooled_image(x, self.image_size, self.downsample, "ConvEncoder")

    def _trunk(self, x: torch.Tensor) -> torch.Tensor:
        if self.coords is not None:
            x = self.coords(x)
        if self._channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.head(self.convs(x).flatten(1))

    def forward_flops(self) -> int:
        """Multiply-adds x 2 of one image's forward pass (convs and the linear head; pooling ignored)."""
        flops, s = 0, self.image_size // self.downsample
        for m in self.convs:
            if isinstance(m, nn.Conv2d):
                s = (s + 1) // 2
                flops += 2 * s * s * m.out_channels * m.in_channels * m.kernel_size[0] * m.kernel_size[1]
        return flops + 2 * self.head.in_features * self.head.out_features


class KeypointEncoder(_ImageEncoder):
    """Spatial-softmax keypoints (Levine et al. 2016, *End-to-end training of deep visuomotor policies*; Finn et al.
    2016, *Deep spatial autoencoders*): stride-1 3x3 convs, one softmax over the image per keypoint channel, the
    expected ``(x, y)`` of each, and an MLP on those ``2 K`` coordinates.

    ``[*B, C, image_size, image_size]`` (uint8 or float in [0, 1]) ``-> [*B, out_dim]``.

    For scenes whose state is where a few small objects are (the dm-control point mass is a 2x2-pixel dot at 64x64,
    and a 3 cm success radius is 3 pixels), the strided conv net has to carry a dot's place through four
    downsamplings; the softmax reads it out to a fraction of a pixel instead. Regressing the point mass's position
    from 2,500 random frames (Adam at batch 128, 500 frames held out), held-out median error after 1,200 steps, two
    initialisations: 0.32 / 1.09 cm with the defaults here, 3.52 / 3.18 cm with :class:`ConvEncoder` (which stays
    near there from step 800). ``channels=(16, 16), keypoints=16`` reached 0.32-0.37 cm after 400 steps over three
    initialisations, at about 3x the cost.

    Args:
        out_dim: output size.
        in_channels: image channels (default 3).
        image_size: input height and width (default 64).
        channels: widths of the stride-1 3x3 convs before the keypoint conv (default ``(8, 8)``).
        keypoints: keypoint channels ``K`` (default 8).
        downsample: average-pool factor applied to the input first (default 2; must divide ``image_size``).
        hidden: width of the MLP on the keypoint coordinates (default 256).
    """

    def __init__(self, out_dim: int, in_channels: int = 3, image_size: int = 64,
                 channels: Sequence[int] = (8, 8), keypoints: int = 8, downsample: int = 2, hidden: int = 256):
        super().__init__()
        self.in_channels, self.out_dim, self.image_size = int(in_channels), int(out_dim), int(image_size)
        self.downsample, self.keypoints = int(downsample), int(keypoints)
        if self.downsample < 1 or self.image_size % self.downsample:
            raise ValueError(f"KeypointEncoder downsample must be >= 1 and divide image_size={self.image_size}, "
                             f"got {downsample!r}")
        if self.keypoints < 1:
            raise ValueError(f"KeypointEncoder keypoints must be >= 1, got {keypoints!r}")
        layers: list[nn.Module] = []
        c = self.in_channels
        for ch in channels:
            layers += [nn.Conv2d(c, int(ch), 3, padding=1), nn.ReLU()]
            c = int(ch)
        layers.append(nn.Conv2d(c, self.keypoints, 3, padding=1))
        self.convs = nn.Sequential(*layers)
        self.log_temperature = nn.Parameter(torch.zeros(()))  # softmax sharpness, learned
        self.head = nn.Sequential(nn.Linear(2 * self.keypoints, int(hidden)), nn.ReLU(),
                                  nn.Linear(int(hidden), self.out_dim))
        s = self.image_size // self.downsample
        self.register_buffer("grid", torch.linspace(-1.0, 1.0, s), persistent=False)

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        return _pooled_image(x, self.image_size, self.downsample, "KeypointEncoder")

    def keypoints_of(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, C, H, W]`` prepared images -> ``[N, 2 K]``: each keypoint's expected x (first ``K``), then y."""
        f = self.convs(x.contiguous(memory_format=torch.channels_last))  # oneDNN: stride-1 convs ~2x faster
        n, k, h, w = f.shape
        a = torch.softmax(f.flatten(2) * self.log_temperature.exp(), dim=-1).view(n, k, h, w)
        ex = a.sum(dim=2) @ self.grid  # [N, K]: marginal over rows, expectation over columns
        ey = a.sum(dim=3) @ self.grid
        return torch.cat([ex, ey], dim=-1)

    def _trunk(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.keypoints_of(x))

    def forward_flops(self) -> int:
        """Multiply-adds x 2 of one image's forward pass (convs and the MLP; pooling and the softmax ignored)."""
        s = self.image_size // self.downsample
        flops = sum(2 * s * s * m.out_channels * m.in_channels * 9 for m in self.convs if isinstance(m, nn.Conv2d))
        return flops + sum(2 * m.in_features * m.out_features for m in self.head if isinstance(m, nn.Linear))


class AddCoords(nn.Module):
    """CoordConv input layer (Liu et al. 2018): appends x and y coordinate channels in ``[-1, 1]``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, _, h, w = x.shape
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype).view(1, 1, h, 1).expand(n, 1, h, w)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype).view(1, 1, 1, w).expand(n, 1, h, w)
        return torch.cat([x, xs, ys], dim=1)


class _BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return torch.relu(y + (x if self.down is None else self.down(x)))


class ResNet18Encoder(_ImageEncoder):
    """ResNet-18 trunk (4 stages x 2 basic blocks, widths 64-128-256-512) with a CoordConv input (paper 6.8).

    ``[*B, C, H, W] -> [*B, out_dim]`` through global average pooling and a linear layer. Written here because
    torchvision does not import beside the torch used on these machines. ``base_width`` scales all stages
    (64 gives the standard layout). Uses BatchNorm: call ``.eval()`` for deterministic embeddings.

    Args:
        out_dim: output size.
        in_channels: image channels (default 3); CoordConv adds 2 more internally.
        coord_conv: append coordinate channels before the stem (default True).
        base_width: width of the first stage (default 64).
    """

    def __init__(self, out_dim: int, in_channels: int = 3, coord_conv: bool = True, base_width: int = 64):
        super().__init__()
        self.in_channels, self.out_dim = int(in_channels), int(out_dim)
        self.coords = AddCoords() if coord_conv else None
        c0 = self.in_channels + (2 if coord_conv else 0)
        w = int(base_width)
        self.stem = nn.Sequential(nn.Conv2d(c0, w, 7, 2, 3, bias=False), nn.BatchNorm2d(w), nn.ReLU(),
                                  nn.MaxPool2d(3, 2, 1))
        blocks, cin = [], w
        for i, cout in enumerate((w, 2 * w, 4 * w, 8 * w)):
            blocks += [_BasicBlock(cin, cout, 1 if i == 0 else 2), _BasicBlock(cout, cout, 1)]
            cin = cout
        self.blocks = nn.Sequential(*blocks)
        self.head = nn.Linear(cin, self.out_dim)

    def _trunk(self, x: torch.Tensor) -> torch.Tensor:
        if self.coords is not None:
            x = self.coords(x)
        y = self.blocks(self.stem(x.contiguous(memory_format=torch.channels_last)))  # oneDNN's fast layout
        return self.head(y.mean(dim=(-2, -1)))


class PairFusion(Choice):
    """How a two-input head (inverse model, advantage head, goal policy) sees its pair (``algo.pair_fusion``)."""

    auto = "auto"  # early with the small conv or keypoint encoders on images, late otherwise
    late = "late"  # Siamese: one encoder per observation, the head on [e(x), e(y), e(y) - e(x)]
    early = "early"  # one encoder over the stacked pair [x, y, y - x] (image channels), the head on its features


def resolve_pair_fusion(kind: str | PairFusion, obs_shape: Sequence[int], key: str = "pair fusion",
                        encoder: str | Encoder = "auto") -> PairFusion:
    """The concrete fusion for ``obs_shape`` beside ``encoder`` (the other heads' encoder kind): ``auto`` is
    ``early`` for ``(C, H, W)`` observations with the ``conv`` or ``keypoints`` encoder (``auto`` resolves to
    ``conv`` there) and ``late`` otherwise: flat observations, and ResNet-18, whose trunk takes single frames."""
    kind = PairFusion.parse(kind, key)
    if kind != PairFusion.auto:
        return kind
    image = len(tuple(obs_shape)) == 3
    return (PairFusion.early if image and resolve_encoder(encoder, obs_shape) in (Encoder.conv, Encoder.keypoints)
            else PairFusion.late)


class PairEncoder(nn.Module):
    """Early fusion of an observation pair: ``(x, y) -> [*B, out_dim]`` from one encoder over ``[x, y, y - x]``.

    A Siamese encoder must squeeze each frame into a vector before the pair is compared, so a move of a few pixels
    between ``x`` and ``y`` (one move of the pixel maze is 6 pixels at 64x64) survives only as a small difference
    of two large feature vectors. Stacking the pair as channels lets the first conv see the displacement itself.
    On the replay of a pixel C-maze run (14,000 one-move transitions to train, 1,840 held out), an inverse model
    built on this encoder reached a held-out action accuracy of 0.76 after 1,500 Adam steps and 0.93 (with
    CoordConv) after 4,500, against 0.57 and 0.90 for the Siamese small conv, in two thirds of its time (157 s
    against 236 s for the 4,500 steps on 2 CPU cores).

    Images ``(C, H, W)``: both frames are average-pooled by ``downsample`` (uint8 fast path), stacked with their
    difference as ``3 C`` channels, given two CoordConv channels (``coord_conv``), and run through the small conv
    trunk of :class:`ConvEncoder`. Flat observations ``(D,)``: an MLP on the ``3 D`` concatenation.

    Args:
        obs_shape: observation shape without batch dimensions, ``(D,)`` or ``(C, H, W)`` (square).
        out_dim: output size.
        hidden: MLP widths (flat observations; default ``(256,)``).
        downsample: average-pool factor of the frames (images; default 2).
        coord_conv: append coordinate channels (images; default True).
        channels: conv widths (images; default ``(16, 32, 32, 32)``).
    """

    def __init__(self, obs_shape: Sequence[int], out_dim: int, *, hidden: Sequence[int] = (256,),
                 downsample: int = 2, coord_conv: bool = True, channels: Sequence[int] = (16, 32, 32, 32)):
        super().__init__()
        self.obs_shape = tuple(int(s) for s in obs_shape)
        self.out_dim = int(out_dim)
        self.image = len(self.obs_shape) == 3
        if self.image:
            c, h, w = self.obs_shape
            if h != w:
                raise ValueError(f"PairEncoder needs square images, got obs_shape {self.obs_shape}")
            self.downsample = int(downsample)
            if self.downsample < 1 or h % self.downsample:
                raise ValueError(f"PairEncoder downsample must be >= 1 and divide the image size {h}, "
                                 f"got {downsample!r}")
            self.image_size = h
            self.trunk = ConvEncoder(self.out_dim, in_channels=3 * c, image_size=h // self.downsample,
                                     channels=channels, downsample=1, coord_conv=coord_conv)
            self.trunk._channels_last = self.downsample == 1  # as ConvEncoder: only at full resolution
        elif len(self.obs_shape) == 1:
            self.trunk = MLPEncoder(3 * self.obs_shape[0], self.out_dim, hidden=hidden)
        else:
            raise ValueError(f"PairEncoder: observations must be flat (obs_dim,) or images (C, H, W), got shape "
                             f"{self.obs_shape}")

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if x.shape != y.shape:
            raise ValueError(f"PairEncoder takes two batches of the same shape, got {tuple(x.shape)} and "
                             f"{tuple(y.shape)}")
        n = len(self.obs_shape)
        if tuple(x.shape[x.dim() - n:]) != self.obs_shape:
            raise ValueError(f"PairEncoder was built for observations of shape {self.obs_shape}, got {tuple(x.shape)}")
        lead = x.shape[:x.dim() - n]
        if not self.image:
            fx = x if torch.is_floating_point(x) else x.float()
            fy = y if torch.is_floating_point(y) else y.float()
            return self.trunk(torch.cat([fx, fy, fy - fx], dim=-1))
        fx = _pooled_image(x.reshape(-1, *self.obs_shape), self.image_size, self.downsample, "PairEncoder")
        fy = _pooled_image(y.reshape(-1, *self.obs_shape), self.image_size, self.downsample, "PairEncoder")
        out = self.trunk._trunk(torch.cat([fx, fy, fy - fx], dim=1))
        return out.reshape(*lead, out.shape[-1])


class EnsembleEncoder(nn.Module):
    """Independent encoders side by side: ``[*B, *obs] -> [*B, K * member_dim]``, the members' outputs concatenated
    and divided by ``K ** (1 / p)``.

    The divisor makes the ``p``-norm distance between two such embeddings the power mean of order ``p`` of the
    members' own distances, ``(mean_k ||z_k(x) - z_k(y)||_p ** p) ** (1 / p)``: one member's short distance does
    not make the pair close while the others keep it far, the pessimistic aggregation SoRB uses against wormholes
    (there the maximum over an ensemble of distance estimates; the power mean lies between the mean and it, and
    keeps a single Minkowski distance, so whatever caches and scans embeddings works unchanged).
    :meth:`split` gives each member's embedding back, for losses that train the members apart.

    Args:
        members: ``K >= 1`` encoders with the same ``out_dim`` (built from separate initialisations).
        p: the norm order of the distance the embedding is used with (default 2).
    """

    def __init__(self, members: Sequence[nn.Module], p: float = 2.0):
        super().__init__()
        members = list(members)
        if not members:
            raise ValueError("EnsembleEncoder needs at least one member, got none")
        dims = [int(getattr(m, "out_dim", -1)) for m in members]
        if any(d <= 0 for d in dims) or len(set(dims)) != 1:
            raise ValueError(f"EnsembleEncoder members need one positive out_dim, got {dims}")
        if not p > 0:
            raise ValueError(f"EnsembleEncoder needs p > 0, got p={p}")
        self.members = nn.ModuleList(members)
        self.num_members, self.member_dim, self.p = len(members), dims[0], float(p)
        self.out_dim = self.num_members * self.member_dim
        self._norm = float(self.num_members) ** (1.0 / self.p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([m(x) for m in self.members], dim=-1) / self._norm

    def split(self, z: torch.Tensor) -> torch.Tensor:
        """``[*B, K * member_dim] -> [*B, K, member_dim]``: each member's own embedding (the divisor undone)."""
        if z.shape[-1] != self.out_dim:
            raise ValueError(f"EnsembleEncoder.split expects embeddings of size {self.out_dim}, got {tuple(z.shape)}")
        return z.unflatten(-1, (self.num_members, self.member_dim)) * self._norm


class Encoder(Choice):
    """The encoders :func:`make_encoder` builds (``algo.encoder``)."""

    auto = "auto"  # follows the observation kind: mlp for flat (state) observations, conv for images
    mlp = "mlp"  # flat (state) observations
    conv = "conv"  # small conv net, images (the CPU default for pixels)
    keypoints = "keypoints"  # spatial-softmax keypoints, images of a few small objects (dm-control pixels)
    resnet18 = "resnet18"  # the paper's ResNet-18 + CoordConv, images


ENCODER_KINDS = Encoder.names()


def resolve_encoder(kind: str | Encoder, obs_shape: Sequence[int], key: str = "encoder kind") -> Encoder:
    """The concrete encoder for ``obs_shape``: ``auto`` picks ``mlp`` for flat and ``conv`` for ``(C, H, W)``
    observations; an explicit kind that does not fit the observation raises ``ValueError`` naming ``key``."""
    obs_shape = tuple(int(s) for s in obs_shape)
    kind = Encoder.parse(kind, key)
    if len(obs_shape) not in (1, 3):
        raise ValueError(f"{key}: observations must be flat (obs_dim,) or images (C, H, W), got shape {obs_shape}")
    image = len(obs_shape) == 3
    if kind == Encoder.auto:
        return Encoder.conv if image else Encoder.mlp
    if image and kind == Encoder.mlp:
        raise ValueError(f"{key}='mlp' needs flat (state) observations, got images of shape {obs_shape}; "
                         f"use auto, conv, keypoints or resnet18")
    if not image and kind != Encoder.mlp:
        raise ValueError(f"{key}={kind.value!r} needs images (C, H, W), got flat observations of shape "
                         f"{obs_shape}; use auto or mlp")
    return kind


def make_encoder(kind: str | Encoder, obs_shape: Sequence[int], out_dim: int, **kwargs) -> nn.Module:
    """Builds an encoder by name.

    Args:
        kind: ``"mlp"`` (``obs_shape=(obs_dim,)``), ``"conv"``, ``"keypoints"`` or ``"resnet18"``
            (``obs_shape=(C, H, W)``), or
            ``"auto"`` (``mlp`` for flat, ``conv`` for image shapes).
        obs_shape: observation shape without batch dimensions.
        out_dim: output size.
        **kwargs: forwarded to the encoder class (e.g. ``hidden=(128, 128)``, ``coord_conv=False``).
    """
    obs_shape = tuple(int(s) for s in obs_shape)
    kind = Encoder.parse(kind, "encoder kind")
    if kind == "auto":
        kind = resolve_encoder(kind, obs_shape)
    if kind == "mlp":
        if len(obs_shape) != 1:
            raise ValueError(f"make_encoder('mlp') needs a flat obs_shape (obs_dim,), got {obs_shape}")
        return MLPEncoder(obs_shape[0], out_dim, **kwargs)
    if kind in ("conv", "keypoints", "resnet18"):
        if len(obs_shape) != 3:
            raise ValueError(f"make_encoder({kind!r}) needs obs_shape (C, H, W), got {obs_shape}")
        if kind in ("conv", "keypoints"):
            cls = ConvEncoder if kind == "conv" else KeypointEncoder
            if obs_shape[1] != obs_shape[2]:
                raise ValueError(f"{cls.__name__} needs square images, got obs_shape {obs_shape}")
            return cls(out_dim, in_channels=obs_shape[0], image_size=obs_shape[1], **kwargs)
        return ResNet18Encoder(out_dim, in_channels=obs_shape[0], **kwargs)
