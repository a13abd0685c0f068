"""Reward networks: r(s) or r(s, a), described completely by a ``RewardSpec``.

    r(x) = (clamp(MLP((x_I - mu) / sigma), -c, c) - shift) / scale

with x_I the observation entries the reward reads (and the action, for r(s, a)), mu and sigma an
optional input normalization, and (shift, scale) an output standardization: a learned reward is
defined only up to shift and scale, but a learner that reuses it is not scale-invariant, so an
artifact may carry the affine map that puts it on a known scale.

The spec (inputs, observation indices, normalization, layer sizes, output clamp) travels with
the weights in every artifact, so loading a reward never requires re-declaring its architecture.
The same forward function serves one network (``RewardNet``) and a population of them whose
parameters carry a leading (N,) dimension (ML-IRL over several seeds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from itertools import pairwise
from typing import Any, Literal

import torch
from torch import nn

Inputs = Literal["state", "state_action"]


@dataclass(frozen=True)
class RewardSpec:
    """Everything needed to rebuild a reward network from its weights."""

    inputs: Inputs
    """'state' for r(s), 'state_action' for r(s, a)"""
    obs_dim: int
    """observation size of the source environment"""
    act_dim: int
    """action size of the source environment"""
    obs_indices: tuple[int, ...] | None = None
    """observation entries the reward reads (None: all)"""
    hidden: tuple[int, ...] = (128, 128)
    """hidden layer sizes (ReLU); () for a reward linear in its inputs"""
    clamp: float | None = 10.0
    """outputs are clamped to [-clamp, clamp] (None: unbounded)"""
    obs_mean: tuple[float, ...] | None = None
    """per-entry normalization of the selected observation entries (None: none)"""
    obs_std: tuple[float, ...] | None = None
    out_shift: float = 0.0
    """subtracted from the clamped output (see the module docstring)"""
    out_scale: float = 1.0
    """the shifted output is divided by it"""

    @property
    def obs_features(self) -> int:
        return self.obs_dim if self.obs_indices is None else len(self.obs_indices)

    @property
    def in_features(self) -> int:
        return self.obs_features + (self.act_dim if self.inputs == "state_action" else 0)

    @property
    def sizes(self) -> tuple[int, ...]:
        return (self.in_features, *self.hidden, 1)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, document: dict[str, Any]) -> RewardSpec:
        tuples = {k: tuple(v) if isinstance(v, list) else v for k, v in document.items()}
        return cls(**tuples)


def features(
    spec: RewardSpec, obs: torch.Tensor, actions: torch.Tensor | None = None
) -> torch.Tensor:
    """The network's input: selected, normalized observation entries (and the action)."""
    x = obs if spec.obs_indices is None else obs[..., list(spec.obs_indices)]
    if spec.obs_mean is not None:
        mean = torch.tensor(spec.obs_mean, dtype=x.dtype, device=x.device)
        std = torch.tensor(spec.obs_std, dtype=x.dtype, device=x.device)
        x = (x - mean) / std
    if spec.inputs == "state_action":
        if actions is None:
            raise ValueError("this reward is r(s, a): pass the actions too")
        x = torch.cat((x, actions.to(x.dtype)), dim=-1)
    return x


Layers = Sequence[tuple[torch.Tensor, torch.Tensor]]
"""(weight, bias) per layer: (in, out) and (out,), or for a population (N, in, out) and (N, 1, out)"""


def matmul(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """x @ w; for a population (N, rows, k) @ (N, k, cols), a plain 2-D product when N is 1,
    which runs faster than a batch of one."""
    if x.dim() == w.dim() == 3 and x.shape[0] == w.shape[0] == 1:
        return torch.mm(x[0], w[0]).unsqueeze(0)
    return torch.matmul(x, w)


def mlp(layers: Layers, x: torch.Tensor) -> torch.Tensor:
    """A ReLU MLP's forward pass, for one network or a population: x (..., in) or (N, batch, in).
    The one MLP evaluation of the project: rewards here, SAC's actor and critics in
    ``transfer.rl`` (which adds hand-written backward passes)."""
    for i, (weight, bias) in enumerate(layers):
        x = matmul(x, weight) + bias
        if i < len(layers) - 1:
            x = torch.relu(x)
    return x


def unclamped(
    spec: RewardSpec,
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    obs: torch.Tensor,
    actions: torch.Tensor | None = None,
) -> torch.Tensor:
    """MLP(x), before the clamp and the output standardization: shape obs.shape[:-1]. Weights
    are (in, out) or, for a population, (N, in, out) with obs (N, batch, obs_dim); biases (out,)
    or (N, 1, out)."""
    return mlp(list(zip(weights, biases, strict=True)), features(spec, obs, actions)).squeeze(-1)


def forward(
    spec: RewardSpec,
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    obs: torch.Tensor,
    actions: torch.Tensor | None = None,
) -> torch.Tensor:
    """Rewards of shape obs.shape[:-1] (shapes as in ``unclamped``)."""
    x = unclamped(spec, weights, biases, obs, actions)
    if spec.clamp is not None:
        x = x.clamp(-spec.clamp, spec.clamp)
    if spec.out_shift != 0.0 or spec.out_scale != 1.0:
        x = (x - spec.out_shift) / spec.out_scale
    return x


def init_parameters(
    spec: RewardSpec, generator: torch.Generator, members: int | None = None
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """``nn.Linear``'s default init; with ``members``, a leading population dimension."""
    weights, biases = [], []
    lead = () if members is None else (members,)
    for fan_in, fan_out in pairwise(spec.sizes):
        bound = fan_in**-0.5
        weights.append((torch.rand(*lead, fan_in, fan_out, generator=generator) * 2 - 1) * bound)
        bias_shape = (fan_out,) if members is None else (members, 1, fan_out)
        biases.append((torch.rand(*bias_shape, generator=generator) * 2 - 1) * bound)
    return weights, biases


class RewardNet(nn.Module):
    """One learned reward; call it as ``net(obs)`` or ``net(obs, actions)``."""

    def __init__(
        self,
        spec: RewardSpec,
        weights: list[torch.Tensor] | None = None,
        biases: list[torch.Tensor] | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.spec = spec
        if weights is None or biases is None:
            weights, biases = init_parameters(spec, torch.Generator().manual_seed(seed))
        expected = list(pairwise(spec.sizes))
        if [tuple(w.shape) for w in weights] != expected or [tuple(b.shape) for b in biases] != [
            (o,) for _, o in expected
        ]:
            raise ValueError(f"weights do not fit the reward spec {spec.sizes}")
        self.weights = nn.ParameterList([nn.Parameter(w.detach().clone().float()) for w in weights])
        self.biases = nn.ParameterList([nn.Parameter(b.detach().clone().float()) for b in biases])

    def forward(self, obs: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        return forward(self.spec, list(self.weights), list(self.biases), obs, actions)

    def clamp_side(self, obs: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        """+1 where the output sits on the upper clamp, -1 on the lower, 0 elsewhere (all 0
        without a clamp): where the reward's gradient is zero. Shape obs.shape[:-1]."""
        raw = unclamped(self.spec, list(self.weights), list(self.biases), obs, actions)
        if self.spec.clamp is None:
            return torch.zeros_like(raw)
        return (raw >= self.spec.clamp).float() - (raw <= -self.spec.clamp).float()

    def tensors(self) -> dict[str, torch.Tensor]:
        named = {f"weight_{i}": w for i, w in enumerate(self.weights)}
        return named | {f"bias_{i}": b for i, b in enumerate(self.biases)}

    @classmethod
    def from_tensors(cls, spec: RewardSpec, tensors: dict[str, torch.Tensor]) -> RewardNet:
        layers = len(spec.sizes) - 1
        try:
            weights = [tensors[f"weight_{i}"] for i in range(layers)]
            biases = [tensors[f"bias_{i}"] for i in range(layers)]
        except KeyError as missing:
            raise ValueError(f"reward weights lack {missing}") from None
        return cls(spec, weights, biases)
