"""Networks of the value-learning baselines (paper 6.7, Fig. 8/9): a VAE and SPTM's reachability network.

* :class:`VAE`: an encoder giving ``(mu, log_var)`` of a diagonal Gaussian posterior, and a decoder. Its distance
  between two observations is the L2 distance between their posterior means, ``||mu(o) - mu(g)||``.
* :class:`ReachabilityNetwork`: SPTM's Siamese classifier ``R(o, o')``: a shared encoder and an MLP over the two
  embeddings giving two logits, ``[not reachable, reachable]``. Its distance is the predicted probability that the
  pair is *not* reachable in one step, ``1 - p(reachable)`` (in ``[0, 1]``).
* :func:`make_decoder`: the decoder matching :func:`~uvpn_rl.modules.make_encoder`'s kinds (an MLP for state
  vectors, transposed convolutions for images).

Both offer ``embed(obs)`` (the latent drawn in Fig. 9) and ``distance(a, b)`` ``[*B]``, like
:class:`~uvpn_rl.modules.DistanceValue`, so the comparison reads every method the same way.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .encoders import MLPEncoder
from .networks import PairHead, check_same_shape

__all__ = ["VAE", "ConvDecoder", "ReachabilityNetwork", "make_decoder"]


class ConvDecoder(nn.Module):
    """``[*B, latent_dim] -> [*B, C, image_size, image_size]`` logits: a linear layer to ``channels[0] x s x s``
    (``s = image_size / 2^len(channels)``), then one 4x4 stride-2 transposed conv per entry of ``channels`` (the
    last one to ``out_channels``). The mirror of :class:`~uvpn_rl.modules.ConvEncoder`."""

    def __init__(self, latent_dim: int, out_channels: int = 3, image_size: int = 64,
                 channels: Sequence[int] = (32, 32, 32, 16)):
        super().__init__()
        n = len(channels)
        if image_size % (2 ** n):
            raise ValueError(f"ConvDecoder: image_size {image_size} is not divisible by 2^{n}")
        self.latent_dim, self.out_channels, self.image_size = int(latent_dim), int(out_channels), int(image_size)
        self.s, self.c0 = image_size // 2 ** n, int(channels[0])
        self.head = nn.Linear(self.latent_dim, self.c0 * self.s * self.s)
        layers: list[nn.Module] = []
        widths = [int(c) for c in channels[1:]] + [self.out_channels]
        c = self.c0
        for i, w in enumerate(widths):
            layers.append(nn.ConvTranspose2d(c, w, 4, stride=2, padding=1))
            if i < len(widths) - 1:
                layers.append(nn.ReLU())
            c = w
        self.deconvs = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        lead = z.shape[:-1]
        y = torch.relu(self.head(z.reshape(-1, self.latent_dim))).reshape(-1, self.c0, self.s, self.s)
        y = self.deconvs(y)
        return y.reshape(*lead, *y.shape[-3:])


def make_decoder(kind: str, obs_shape: Sequence[int], latent_dim: int, **kwargs) -> nn.Module:
    """The decoder for :func:`~uvpn_rl.modules.make_encoder`'s ``kind``: ``"mlp"`` gives an :class:`MLPEncoder`
    ``latent_dim -> obs_dim`` (``kwargs`` e.g. ``hidden=``), the image kinds (``"conv"``, ``"resnet18"``) a
    :class:`ConvDecoder` to ``obs_shape = (C, H, W)``."""
    obs_shape = tuple(int(s) for s in obs_shape)
    if str(kind) == "mlp":
        if len(obs_shape) != 1:
            raise ValueError(f"make_decoder('mlp') needs a flat obs_shape (obs_dim,), got {obs_shape}")
        return MLPEncoder(latent_dim, obs_shape[0], **kwargs)
    if len(obs_shape) != 3 or obs_shape[1] != obs_shape[2]:
        raise ValueError(f"make_decoder({kind!r}) needs square images (C, H, H), got {obs_shape}")
    return ConvDecoder(latent_dim, out_channels=obs_shape[0], image_size=obs_shape[1], **kwargs)


class VAE(nn.Module):
    """Variational auto-encoder (Kingma & Welling 2014) with a diagonal Gaussian posterior.

    Args:
        encoder: maps observations to ``2 * latent_dim`` values: the posterior mean and log-variance.
        decoder: maps ``[*B, latent_dim]`` to the reconstruction (logits for images, values for state vectors).
        latent_dim: size of the latent (2 in the paper's Fig. 9).
    """

    def __init__(self, encoder: nn.Module, decoder: nn.Module, latent_dim: int):
        super().__init__()
        self.encoder, self.decoder, self.latent_dim = encoder, decoder, int(latent_dim)

    def posterior(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mu, log_var)``, each ``[*B, latent_dim]``."""
        h = self.encoder(obs)
        if h.shape[-1] != 2 * self.latent_dim:
            raise ValueError(f"VAE encoder gives {h.shape[-1]} outputs; expected 2 * latent_dim = "
                             f"{2 * self.latent_dim}")
        mu, log_var = h.split(self.latent_dim, dim=-1)
        return mu, log_var.clamp(-10.0, 10.0)

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """The posterior mean ``mu(obs)`` ``[*B, latent_dim]``."""
        return self.posterior(obs)[0]

    def distance_from_embeddings(self, za: torch.Tensor, zb: torch.Tensor) -> torch.Tensor:
        return torch.linalg.vector_norm(za - zb, dim=-1)

    def distance(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """``||mu(a) - mu(b)||`` ``[*B]``."""
        check_same_shape(a, b, "observation", "other observation")
        z = self.embed(torch.stack([a, b]))
        return self.distance_from_embeddings(z[0], z[1])

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(z)


class ReachabilityNetwork(PairHead):
    """SPTM's reachability network ``R(o, o') -> [not reachable, reachable]`` logits ``[*B, 2]`` (Savinov et al.
    2018): a Siamese encoder and an MLP head (:class:`PairHead`'s ``[e(o), e(o'), e(o') - e(o)]`` features).

    ``distance(a, b) = 1 - softmax(R(a, b))[..., 1]``: the predicted probability that ``b`` is not one step from
    ``a``. ``embed(obs)`` gives the encoder features. See :class:`PairHead` for the constructor arguments.
    """

    REACHABLE = 1

    def __init__(self, encoder: nn.Module | int, *, feature_dim: int | None = None,
                 hidden: Sequence[int] = (256, 256), observation_key="observation",
                 other_key=("next", "observation"), out_key="reachability_logits"):
        super().__init__(encoder, 2, feature_dim=feature_dim, hidden=hidden, first_key=observation_key,
                         second_key=other_key, out_key=out_key)

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encode(obs)

    def distance_from_embeddings(self, za: torch.Tensor, zb: torch.Tensor) -> torch.Tensor:
        za, zb = torch.broadcast_tensors(za, zb)
        return 1.0 - torch.softmax(self.scores_from_features(za, zb), -1)[..., self.REACHABLE]

    def distance(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return 1.0 - torch.softmax(self.scores(a, b), -1)[..., self.REACHABLE]
