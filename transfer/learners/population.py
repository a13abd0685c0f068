"""A population of reward networks, one per member (seed), and per-member snapshots of them.

Members are trained at once: each parameter is one tensor (N, ...) whose row i is member i's, so
that one forward pass and one Adam step serve all N (``rewards.nets.forward`` batches over N).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from rewards import nets
from rewards.nets import RewardSpec
from transfer.common import seeding
from transfer.common.seeding import Stream


class PopulationNet:
    """N independent MLPs of one ``RewardSpec`` (one per member), parameters stacked on dim 0."""

    def __init__(self, spec: RewardSpec, seeds: list[int], net: int) -> None:
        """Member i starts from seeds[i]'s ``Stream.NET_INIT`` stream for network ``net``."""
        self.spec = spec
        per_member = [
            nets.init_parameters(spec, seeding.torch_generator(s, Stream.NET_INIT, net))
            for s in seeds
        ]
        self.weights = [
            torch.stack([m[0][i] for m in per_member]).requires_grad_(True)
            for i in range(len(per_member[0][0]))
        ]
        self.biases = [
            torch.stack([m[1][i] for m in per_member])[:, None].requires_grad_(True)
            for i in range(len(per_member[0][1]))
        ]

    @property
    def parameters(self) -> list[torch.Tensor]:
        return [*self.weights, *self.biases]

    def __call__(self, obs: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        """obs (N, ..., obs_dim) [, actions (N, ..., act_dim)] -> (N, ...)."""
        n, shape = obs.shape[0], obs.shape[:-1]
        flat_obs = obs.reshape(n, -1, obs.shape[-1])
        flat_act = None if actions is None else actions.reshape(n, -1, actions.shape[-1])
        return nets.forward(self.spec, self.weights, self.biases, flat_obs, flat_act).reshape(shape)

    def tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        return {f"{prefix}{i}": p for i, p in enumerate(self.parameters)}

    def load_tensors(self, prefix: str, tensors: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for i, p in enumerate(self.parameters):
                p.copy_(tensors[f"{prefix}{i}"])


class BestSnapshot:
    """Per member, a copy of some parameter tensors (each (N, ...)) as they were at the
    iteration that scored highest so far by one measure (the true return, closeness to the
    expert's states), with that score and iteration."""

    def __init__(self, tensors: list[torch.Tensor]) -> None:
        self.tensors = [t.detach().clone() for t in tensors]
        self.score = torch.full((len(tensors[0]),), -math.inf)
        self.iteration = [0] * len(tensors[0])

    @torch.no_grad()
    def offer(self, scores: torch.Tensor, tensors: list[torch.Tensor], iteration: int) -> None:
        """Keep member i's ``tensors`` if ``scores[i]`` (N,) beats its best so far."""
        for i in np.flatnonzero((scores > self.score).numpy()):
            for snapshot, t in zip(self.tensors, tensors, strict=True):
                snapshot[i] = t[i]
            self.score[i], self.iteration[i] = scores[i], iteration

    def state(self, prefix: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        tensors = {f"{prefix}_{i}": t for i, t in enumerate(self.tensors)}
        return tensors | {f"{prefix}_score": self.score}, {f"{prefix}_iteration": self.iteration}

    def load_state(self, prefix: str, tensors: dict[str, torch.Tensor], meta: dict) -> None:
        for i, snapshot in enumerate(self.tensors):
            snapshot.copy_(tensors[f"{prefix}_{i}"])
        self.score = tensors[f"{prefix}_score"].clone()
        self.iteration = list(meta[f"{prefix}_iteration"])
