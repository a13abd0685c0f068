"""The tanh-Gaussian policy: its math (shared with SAC) and a stand-alone, loadable actor.

A saved policy is ``NAME.safetensors`` (weights) plus ``NAME.json`` (layer sizes, action
bounds, sha256 of the weights): loading never unpickles and checks the hash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rewards import storage

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


@dataclass(frozen=True)
class TanhGaussianSample:
    """A reparameterized sample a = tanh(mean + std * noise) and what its gradient needs."""

    action: torch.Tensor
    log_prob: torch.Tensor  # summed over the action dimension
    std: torch.Tensor
    tanh_raw: torch.Tensor  # tanh of the raw log-std output


def squash(
    mean: torch.Tensor, raw_log_std: torch.Tensor, noise: torch.Tensor
) -> TanhGaussianSample:
    """Sample the tanh-Gaussian; ``raw_log_std`` is mapped smoothly into [LOG_STD_MIN, LOG_STD_MAX]."""
    tanh_raw = torch.tanh(raw_log_std)
    log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (tanh_raw + 1)
    std = log_std.exp()
    u = mean + std * noise
    action = torch.tanh(u)
    # log N(u; mean, std) - log |d tanh(u)/du|, with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))
    log_prob = -0.5 * noise.square() - log_std - _HALF_LOG_2PI
    log_prob = log_prob - 2.0 * (math.log(2.0) - u - torch.nn.functional.softplus(-2.0 * u))
    return TanhGaussianSample(action, log_prob.sum(-1), std, tanh_raw)


def log_prob(
    mean: torch.Tensor, raw_log_std: torch.Tensor, action: torch.Tensor, edge: float = 1e-3
) -> torch.Tensor:
    """log pi(action) of the tanh-Gaussian that ``squash`` samples, summed over the action
    dimension; actions are clipped to [-1 + edge, 1 - edge] first (atanh is infinite at +-1,
    where a clipped expert's actions often sit)."""
    tanh_raw = torch.tanh(raw_log_std)
    log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (tanh_raw + 1)
    u = torch.atanh(action.clamp(-1 + edge, 1 - edge))
    noise = (u - mean) / log_std.exp()
    value = -0.5 * noise.square() - log_std - _HALF_LOG_2PI
    value = value - 2.0 * (math.log(2.0) - u - torch.nn.functional.softplus(-2.0 * u))
    return value.sum(-1)


@dataclass
class Policy:
    """One actor evaluated with NumPy: cheap to call on single observations."""

    weights: list[torch.Tensor]  # w0, b0, w1, b1, ... (biases of shape (1, out))
    sizes: tuple[int, ...]
    action_scale: np.ndarray
    action_bias: np.ndarray

    def __post_init__(self) -> None:
        self._np = [w.detach().cpu().numpy().astype(np.float64) for w in self.weights]
        self.action_scale = np.asarray(self.action_scale, dtype=np.float64)
        self.action_bias = np.asarray(self.action_bias, dtype=np.float64)

    @property
    def act_dim(self) -> int:
        return self.sizes[-1] // 2

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and log-std of the pre-tanh Gaussian for obs of shape (..., obs_dim)."""
        x = np.asarray(obs, dtype=np.float64)
        layers = len(self._np) // 2
        for i in range(layers):
            x = x @ self._np[2 * i] + self._np[2 * i + 1][0]
            if i < layers - 1:
                np.maximum(x, 0.0, out=x)
        mean, raw = x[..., : self.act_dim], x[..., self.act_dim :]
        return mean, LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (np.tanh(raw) + 1)

    def __call__(
        self, obs: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """An action in the environment's bounds."""
        mean, log_std = self.distribution(obs)
        if deterministic:
            u = mean
        else:
            rng = rng or np.random.default_rng()
            u = mean + np.exp(log_std) * rng.standard_normal(mean.shape)
        return np.tanh(u) * self.action_scale + self.action_bias

    def save(self, path: Path, extra: dict | None = None) -> None:
        """Write ``path.safetensors`` and ``path.json`` (``path`` without suffix)."""
        path = Path(path)
        tensors = {f"layer_{i}": w.contiguous() for i, w in enumerate(self.weights)}
        sha = storage.save_tensors(path.with_suffix(".safetensors"), tensors)
        storage.atomic_write_json(
            path.with_suffix(".json"),
            {
                "format": "transfer.policy/1",
                "sizes": list(self.sizes),
                "activation": "relu",
                "distribution": "tanh_gaussian",
                "log_std_bounds": [LOG_STD_MIN, LOG_STD_MAX],
                "action_scale": self.action_scale.tolist(),
                "action_bias": self.action_bias.tolist(),
                "weights": path.with_suffix(".safetensors").name,
                "sha256": sha,
                **(extra or {}),
            },
        )

    @classmethod
    def load(cls, path: Path) -> Policy:
        path = Path(path)
        meta = storage.read_json(path.with_suffix(".json"))
        if meta.get("format") != "transfer.policy/1":
            raise storage.CorruptFileError(f"{path.with_suffix('.json')}: not a policy file")
        tensors, _ = storage.load_tensors(path.with_suffix(".safetensors"), meta["sha256"])
        weights = [tensors[f"layer_{i}"] for i in range(len(tensors))]
        return cls(
            weights,
            tuple(meta["sizes"]),
            np.array(meta["action_scale"]),
            np.array(meta["action_bias"]),
        )
