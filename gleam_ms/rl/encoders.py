"""Feature extractors for SB3 policies on ``GLEAM-Explore-v0``'s flat observation.

Input (the flat Dict made by :mod:`gleam_ms.rl.wrappers`; SB3 hands the values over as float tensors):

- ``ego_map``: (B, 128, 128) map codes ``UNKNOWN=0 FREE=1 OCCUPIED=2 FRONTIER=3`` (the space is
  ``Box(0, 3, uint8)``, so SB3 does not mistake it for an image and does not divide it by 255);
- ``pose_history``: (B, K, 3) previous keyframe poses in the current agent frame (forward m, left m,
  yaw rad).

Output: (B, features_dim) features shared by the actor and the critic.

Map representations (``map_input``; the paper's Table 4 ablation, defined on the ego map codes):

==============  ========================================================================================
``semantic``    the 4 states (unknown, free, occupied, frontier), each a learned ``map_embed_dim``-vector
                (GLEAM's default; the reference code learns one scalar per state)
``probabilistic`` the probabilistic occupancy map's three states as one scalar channel: the occupancy
                probability free 0.0, unknown 0.5, occupied 1.0 (frontier cells are free cells, so 0.0)
``binary``      the binary occupancy map: 1.0 where occupied, 0.0 elsewhere (free, unknown, frontier)
==============  ========================================================================================

Encoders (``encoder``):

- ``locotransformer`` (:class:`LocoTransformerExtractor`): conv tokenizer -> 12 x 12 map tokens with
  learned 2D positional encodings, plus one pose-history token -> Transformer encoder -> pooling over
  *all* tokens (mean or attention) concatenated with the pose token -> MLP. Fixes two bugs of the
  reference (its readout pooled only 32 of the 144 map tokens, and it had no positional encoding). With a
  ``coarse_map`` input (the task's ``observe_coarse_map``) 64 more tokens join, each of a 6.4 m block of the whole
  map (:class:`CoarseMapTokens`), so attention reaches the frontiers beyond the 12.8 m crop.
- ``unet`` (:class:`UNetExtractor`): a small U-Net over the map (the paper's UNet ablation, after
  Ramakrishnan et al.'s occupancy anticipation), a strided conv head, and the same pose MLP.
- ``cnn`` (:class:`CNNExtractor`): the Nature-CNN tokenizer flattened into an MLP, no attention.

:func:`make_policy_kwargs` returns the ``policy_kwargs`` for ``PPO("MultiInputPolicy", ...)``.
"""

from __future__ import annotations

import inspect
from typing import Any, Optional

import gymnasium as gym
import torch
from torch import nn

from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from gleam_ms.core.constants import FREE, FRONTIER, NUM_MAP_STATES, OCCUPIED, UNKNOWN
from gleam_ms.policies.flat_observation import COARSE_KEY

__all__ = [
    "MAP_INPUTS",
    "ENCODERS",
    "MapInput",
    "LocoTransformerExtractor",
    "UNetExtractor",
    "CNNExtractor",
    "make_policy_kwargs",
    "extractor_policy_kwargs",
    "count_parameters",
]

MAP_INPUTS = ("semantic", "probabilistic", "binary")
ENCODERS = ("locotransformer", "unet", "cnn")


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def _check_spaces(observation_space: gym.spaces.Dict) -> tuple[tuple[int, int], tuple[int, int]]:
    """Return ((H, W) of the map, (K, 3) of the pose history); raise a clear error otherwise."""
    if not isinstance(observation_space, gym.spaces.Dict) or {"ego_map", "pose_history"} - set(observation_space.spaces):
        raise ValueError("GLEAM encoders need a flat Dict observation space with 'ego_map' and 'pose_history' "
                         f"(wrap the env with gleam_ms.rl.wrappers.FlattenGleamObservation), got {observation_space}")
    ego, poses = observation_space["ego_map"], observation_space["pose_history"]
    if len(ego.shape) != 2:
        raise ValueError(f"ego_map must be (H, W) map codes, got shape {ego.shape}")
    if len(poses.shape) != 2 or poses.shape[1] != 3:
        raise ValueError(f"pose_history must be (K, 3), got shape {poses.shape}")
    return tuple(ego.shape), tuple(poses.shape)


class CoarseMapTokens(nn.Module):
    """(B, codes, S, S) coarse map fractions -> (B, (S / 4)^2, token_dim) tokens, each of a 4 x 4 block of coarse
    cells (6.4 m at 1.6 m cells), with their own learned row and column positions and a type embedding."""

    def __init__(self, shape: tuple[int, int, int], token_dim: int, hidden: int = 32):
        super().__init__()
        codes, size, _ = shape
        if size % 4:
            raise ValueError(f"the coarse map's side must be a multiple of 4, got {size}")
        self.net = nn.Sequential(nn.Conv2d(codes, hidden, 3, padding=1), nn.ReLU(),
                                 nn.Conv2d(hidden, token_dim, 4, stride=4))
        side = size // 4
        self.row_embedding = nn.Parameter(torch.randn(side, token_dim) * 0.02)
        self.col_embedding = nn.Parameter(torch.randn(side, token_dim) * 0.02)
        self.type_embedding = nn.Parameter(torch.randn(token_dim) * 0.02)

    def forward(self, coarse: torch.Tensor) -> torch.Tensor:
        grid = self.net(coarse.float()).permute(0, 2, 3, 1)             # (B, s, s, D)
        position = self.row_embedding[:, None, :] + self.col_embedding[None, :, :] + self.type_embedding
        return (grid + position).flatten(1, 2)


class MapInput(nn.Module):
    """Turns (B, H, W) map codes into a (B, C, H, W) float image for the chosen representation."""

    def __init__(self, map_input: str = "semantic", embed_dim: int = 8):
        super().__init__()
        if map_input not in MAP_INPUTS:
            raise ValueError(f"unknown map_input {map_input!r}; choose one of {MAP_INPUTS}")
        self.map_input = map_input
        if map_input == "semantic":
            self.embedding = nn.Embedding(NUM_MAP_STATES, embed_dim)
            nn.init.normal_(self.embedding.weight, std=1.0)
            self.out_channels = embed_dim
        else:
            table = torch.zeros(NUM_MAP_STATES)
            if map_input == "probabilistic":
                table[UNKNOWN], table[FREE], table[OCCUPIED], table[FRONTIER] = 0.5, 0.0, 1.0, 0.0
            else:
                table[OCCUPIED] = 1.0
            self.register_buffer("lookup", table, persistent=False)
            self.out_channels = 1

    def forward(self, codes: torch.Tensor) -> torch.Tensor:
        idx = codes.round().long().clamp(0, NUM_MAP_STATES - 1)
        if self.map_input == "semantic":
            return self.embedding(idx).permute(0, 3, 1, 2)
        return self.lookup[idx][:, None]


class PoseHistoryMLP(nn.Module):
    """(B, K, 3) poses -> (B, out_dim); yaw enters as (cos, sin) so +-pi are the same heading.

    ``depth`` hidden layers of ``hidden_dim`` (the reference: 2 x 256, then a projection to the token size).
    """

    def __init__(self, history_length: int, out_dim: int, hidden_dim: int = 256, depth: int = 1):
        super().__init__()
        layers, width = [], history_length * 4
        for _ in range(depth):
            layers += [nn.Linear(width, hidden_dim), nn.ReLU()]
            width = hidden_dim
        self.net = nn.Sequential(*layers, nn.Linear(width, out_dim), nn.ReLU())

    def forward(self, poses: torch.Tensor) -> torch.Tensor:
        # Zero rows (before the episode start) become (0, 0, cos 0 = 1, 0): still distinguishable from
        # real poses through the position, and harmless for the MLP.
        feats = torch.cat([poses[..., :2], torch.cos(poses[..., 2:3]), torch.sin(poses[..., 2:3])], -1)
        return self.net(feats.flatten(1))


def _nature_cnn(in_channels: int) -> nn.Sequential:
    """128 x 128 -> 64 x 12 x 12 (Nature CNN strides 4, 2, 1)."""
    return nn.Sequential(
        nn.Conv2d(in_channels, 32, 8, stride=4), nn.ReLU(),
        nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
        nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(),
    )


class LocoTransformerExtractor(BaseFeaturesExtractor):
    """LocoTransformer-style encoder: map tokens + a pose token -> Transformer -> pooled features.

    Args:
        observation_space: flat Dict with ``ego_map`` (H, W) and ``pose_history`` (K, 3).
        features_dim: size of the output features (the reference: 256).
        map_input: ``semantic`` | ``probabilistic`` | ``binary`` (see the module docstring).
        map_embed_dim: channels of the learned per-state embedding (``semantic`` only).
        token_dim: width of the tokens and of the Transformer.
        num_layers, num_heads, ff_dim: Transformer encoder size (pre-norm, GELU, no dropout).
        pooling: ``mean`` (average of all tokens) or ``attention`` (a learned query attends to all tokens).
        pose_hidden_dim: hidden width of the pose-history MLP (two hidden layers, as the reference).
        head_hidden_dim: hidden width of the readout MLP.

    Shapes: ego_map (B, H, W) -> tokens (B, 1 + h*w, token_dim) (h = w = 12 for 128 x 128)
    -> features (B, features_dim). Default size: about 0.5 M parameters, with the reference's token
    width 64 (the Transformer's cost grows with tokens x width^2, which matters on CPUs).
    """

    def __init__(self, observation_space: gym.spaces.Dict, features_dim: int = 256, map_input: str = "semantic",
                 map_embed_dim: int = 8, token_dim: int = 64, num_layers: int = 2, num_heads: int = 4,
                 ff_dim: int = 256, pooling: str = "mean", pose_hidden_dim: int = 256, head_hidden_dim: int = 512):
        super().__init__(observation_space, features_dim)
        (map_h, map_w), (history_length, _) = _check_spaces(observation_space)
        if pooling not in ("mean", "attention"):
            raise ValueError(f"pooling must be 'mean' or 'attention', got {pooling!r}")
        if token_dim % num_heads:
            raise ValueError(f"token_dim ({token_dim}) must be divisible by num_heads ({num_heads})")
        self.map_encoding = MapInput(map_input, map_embed_dim)
        self.tokenizer = nn.Sequential(_nature_cnn(self.map_encoding.out_channels), nn.Conv2d(64, token_dim, 1))
        with torch.no_grad():
            grid = self.tokenizer(torch.zeros(1, self.map_encoding.out_channels, map_h, map_w)).shape[-2:]
        self.grid_shape = tuple(int(s) for s in grid)
        # Factorised learned 2D positional encoding (row + column) and a type embedding for the pose token.
        self.row_embedding = nn.Parameter(torch.randn(self.grid_shape[0], token_dim) * 0.02)
        self.col_embedding = nn.Parameter(torch.randn(self.grid_shape[1], token_dim) * 0.02)
        self.pose_type_embedding = nn.Parameter(torch.randn(token_dim) * 0.02)
        self.pose_encoder = PoseHistoryMLP(history_length, token_dim, pose_hidden_dim, depth=2)
        self.coarse_tokens = None
        if COARSE_KEY in observation_space.spaces:
            with torch.random.fork_rng():  # the other layers' draws stay those of a model without it (ablations)
                self.coarse_tokens = CoarseMapTokens(observation_space[COARSE_KEY].shape, token_dim)
        layer = nn.TransformerEncoderLayer(token_dim, num_heads, dim_feedforward=ff_dim, dropout=0.0,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, num_layers, norm=nn.LayerNorm(token_dim),
                                                 enable_nested_tensor=False)
        self.pooling = pooling
        if pooling == "attention":
            self.pool_query = nn.Parameter(torch.randn(1, 1, token_dim) * 0.02)
            self.pool_attention = nn.MultiheadAttention(token_dim, num_heads, batch_first=True)
        self.head = nn.Sequential(nn.Linear(2 * token_dim, head_hidden_dim), nn.ReLU(),
                                  nn.Linear(head_hidden_dim, features_dim), nn.ReLU())

    def tokens(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B, 1 + h*w [+ coarse], token_dim) input tokens: the pose token first, then the map tokens row-major,
        then (with a ``coarse_map`` input) the coarse map's tokens."""
        grid = self.tokenizer(self.map_encoding(observations["ego_map"]))   # (B, D, h, w)
        return self.tokens_from_grid(grid, observations)

    def tokens_from_grid(self, grid: torch.Tensor, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        """Tokenizer output (B, D, h, w) and the other inputs -> the input tokens (:meth:`tokens`)."""
        position = self.row_embedding[:, None, :] + self.col_embedding[None, :, :]   # (h, w, D)
        map_tokens = grid.permute(0, 2, 3, 1) + position                 # (B, h, w, D)
        pose_token = self.pose_encoder(observations["pose_history"]) + self.pose_type_embedding
        tokens = [pose_token[:, None], map_tokens.flatten(1, 2)]
        if self.coarse_tokens is not None:
            tokens.append(self.coarse_tokens(observations[COARSE_KEY]))
        return torch.cat(tokens, 1)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.readout(self.tokens(observations))

    def readout(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, T, token_dim) tokens -> (B, features_dim): Transformer, pooling over all tokens, MLP."""
        return self.pooled_features(self.transformer(tokens))

    def pooled_features(self, out: torch.Tensor) -> torch.Tensor:
        """Transformer outputs (B, T, D) -> (B, features_dim): pose token + pooling over all tokens, MLP."""
        if self.pooling == "mean":
            pooled = out.mean(1)
        else:
            query = self.pool_query.expand(out.shape[0], -1, -1)
            pooled = self.pool_attention(query, out, out, need_weights=False)[0][:, 0]
        return self.head(torch.cat([out[:, 0], pooled], -1))


class _DoubleConv(nn.Sequential):
    def __init__(self, cin: int, cout: int):
        super().__init__(nn.Conv2d(cin, cout, 3, padding=1), nn.ReLU(), nn.Conv2d(cout, cout, 3, padding=1), nn.ReLU())


class UNetExtractor(BaseFeaturesExtractor):
    """Small U-Net over the map (paper's UNet ablation) -> strided conv head, concatenated with a pose MLP.

    Map (B, C, 128, 128) -> encoder at 1/2, 1/4, 1/8, 1/16 -> decoder with skips back to 1/4 (32 x 32 x
    ``base_channels*2``) -> two stride-2 convs to 8 x 8 x 16 -> Linear -> ``features_dim - pose_dim``,
    concatenated with the pose MLP's ``pose_dim`` features. About 0.5 M parameters by default.
    """

    def __init__(self, observation_space: gym.spaces.Dict, features_dim: int = 256, map_input: str = "semantic",
                 map_embed_dim: int = 8, base_channels: int = 12, pose_dim: int = 64, pose_hidden_dim: int = 256):
        super().__init__(observation_space, features_dim)
        (map_h, map_w), (history_length, _) = _check_spaces(observation_space)
        if map_h % 16 or map_w % 16:
            raise ValueError(f"the U-Net needs map sides divisible by 16, got {(map_h, map_w)}")
        c = base_channels
        self.map_encoding = MapInput(map_input, map_embed_dim)
        self.stem = nn.Sequential(nn.Conv2d(self.map_encoding.out_channels, c, 3, stride=2, padding=1), nn.ReLU())
        self.down1, self.down2, self.down3 = _DoubleConv(c, 2 * c), _DoubleConv(2 * c, 4 * c), _DoubleConv(4 * c, 8 * c)
        self.pool = nn.MaxPool2d(2)
        self.up3 = nn.ConvTranspose2d(8 * c, 4 * c, 2, stride=2)
        self.dec3 = _DoubleConv(8 * c, 4 * c)
        self.up2 = nn.ConvTranspose2d(4 * c, 2 * c, 2, stride=2)
        self.dec2 = _DoubleConv(4 * c, 2 * c)
        self.reduce = nn.Sequential(nn.Conv2d(2 * c, 32, 3, stride=2, padding=1), nn.ReLU(),
                                    nn.Conv2d(32, 16, 3, stride=2, padding=1), nn.ReLU(), nn.Flatten())
        flat = 16 * (map_h // 16) * (map_w // 16)
        self.map_head = nn.Sequential(nn.Linear(flat, features_dim - pose_dim), nn.ReLU())
        self.pose_encoder = PoseHistoryMLP(history_length, pose_dim, pose_hidden_dim)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        x = self.stem(self.map_encoding(observations["ego_map"]))      # 1/2
        s1 = self.down1(self.pool(x))                                    # 1/4
        s2 = self.down2(self.pool(s1))                                   # 1/8
        bottom = self.down3(self.pool(s2))                               # 1/16
        y = self.dec3(torch.cat([self.up3(bottom), s2], 1))              # 1/8
        y = self.dec2(torch.cat([self.up2(y), s1], 1))                   # 1/4
        return torch.cat([self.map_head(self.reduce(y)), self.pose_encoder(observations["pose_history"])], -1)


class CNNExtractor(BaseFeaturesExtractor):
    """Nature CNN over the map, flattened, concatenated with the pose MLP, then an MLP (no attention)."""

    def __init__(self, observation_space: gym.spaces.Dict, features_dim: int = 256, map_input: str = "semantic",
                 map_embed_dim: int = 8, pose_dim: int = 64, pose_hidden_dim: int = 256):
        super().__init__(observation_space, features_dim)
        (map_h, map_w), (history_length, _) = _check_spaces(observation_space)
        self.map_encoding = MapInput(map_input, map_embed_dim)
        self.cnn = nn.Sequential(_nature_cnn(self.map_encoding.out_channels), nn.Conv2d(64, 8, 1), nn.ReLU(),
                                 nn.Flatten())
        with torch.no_grad():
            flat = self.cnn(torch.zeros(1, self.map_encoding.out_channels, map_h, map_w)).shape[1]
        self.pose_encoder = PoseHistoryMLP(history_length, pose_dim, pose_hidden_dim)
        self.head = nn.Sequential(nn.Linear(flat + pose_dim, features_dim), nn.ReLU(),
                                  nn.Linear(features_dim, features_dim), nn.ReLU())

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        maps = self.cnn(self.map_encoding(observations["ego_map"]))
        return self.head(torch.cat([maps, self.pose_encoder(observations["pose_history"])], -1))


_EXTRACTORS = {"locotransformer": LocoTransformerExtractor, "unet": UNetExtractor, "cnn": CNNExtractor}


def make_policy_kwargs(encoder: str = "locotransformer", map_input: str = "semantic", features_dim: int = 256,
                       ortho_init: bool = False, extractor_kwargs: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """``policy_kwargs`` for ``PPO("MultiInputPolicy", env, policy_kwargs=...)``.

    Actor and critic share the extractor and get linear heads (``net_arch=[]``, as the reference).
    ``ortho_init`` is off by default: SB3's orthogonal init would overwrite the Transformer's own init
    (one of the reference's silent issues); the action head is still SB3's small-gain linear layer.
    """
    if encoder not in _EXTRACTORS:
        raise ValueError(f"unknown encoder {encoder!r}; choose one of {ENCODERS}")
    return extractor_policy_kwargs(_EXTRACTORS[encoder], encoder, map_input, features_dim, ortho_init,
                                   extractor_kwargs)


def extractor_policy_kwargs(extractor_class: type, name: str, map_input: str = "semantic", features_dim: int = 256,
                            ortho_init: bool = False,
                            extractor_kwargs: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """The ``policy_kwargs`` of :func:`make_policy_kwargs` for any extractor class (``name`` labels
    its options in errors): shared extractor, no MLP, Adam with eps 1e-5."""
    if map_input not in MAP_INPUTS:
        raise ValueError(f"unknown map_input {map_input!r}; choose one of {MAP_INPUTS}")
    # Record every constructor argument, defaults included: SB3 stores policy_kwargs in the zip, so a
    # saved model keeps its architecture even if these defaults change later.
    signature = inspect.signature(extractor_class.__init__)
    kwargs = {arg: p.default for arg, p in signature.parameters.items()
              if arg not in ("self", "observation_space") and p.default is not inspect.Parameter.empty}
    unknown = set(extractor_kwargs or {}) - set(kwargs)
    if unknown:
        raise ValueError(f"unknown {name} options {sorted(unknown)}; valid: {sorted(kwargs)}")
    kwargs.update(features_dim=features_dim, map_input=map_input, **(extractor_kwargs or {}))
    return dict(features_extractor_class=extractor_class, features_extractor_kwargs=kwargs,
                share_features_extractor=True, net_arch=[], ortho_init=ortho_init,
                optimizer_class=torch.optim.Adam, optimizer_kwargs=dict(eps=1e-5))
