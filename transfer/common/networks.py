"""Batched ReLU MLPs with hand-written backward passes, on flat parameter buffers.

A population of ``count`` independent networks of one shape is evaluated with one ``baddbmm``
per layer: weights are (count, in, out), inputs (count, batch, in). Parameters live in one flat
(count, numel) view of a larger buffer, so one optimizer step moves every network of a learner.

Small SAC updates on a CPU are dominated by framework overhead, not arithmetic (see
``bench/sac.py``); computing gradients by hand (three products per layer) instead of through
autograd removes most of it. ``tests/test_sac.py`` checks these gradients against autograd.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import torch

Layers = list[tuple[torch.Tensor, torch.Tensor]]


@dataclass(frozen=True)
class MLPSpec:
    """Layer sizes of an MLP, input first, output last; ReLU between layers."""

    sizes: tuple[int, ...]

    @property
    def shapes(self) -> list[tuple[int, int]]:
        """(rows, cols) of w0, b0, w1, b1, ... (biases are (1, out))."""
        return [shape for a, b in pairwise(self.sizes) for shape in ((a, b), (1, b))]

    @property
    def numel(self) -> int:
        return sum(a * b for a, b in self.shapes)


@dataclass
class Cache:
    """What a forward pass keeps for its backward pass: each layer's input."""

    inputs: list[torch.Tensor]


class FlatMLP:
    """``count`` independent MLPs stored in ``flat``, a (count, numel) tensor."""

    def __init__(self, spec: MLPSpec, flat: torch.Tensor) -> None:
        if flat.shape[1:] != (spec.numel,):
            raise ValueError(f"flat parameters of shape {tuple(flat.shape)} do not fit {spec}")
        self.spec, self.flat, self.count = spec, flat, flat.shape[0]
        self.views = self.layers(flat)  # live views: in-place updates of ``flat`` show through

    def init_(self, generators: Sequence[torch.Generator]) -> FlatMLP:
        """``nn.Linear``'s default init (U(+-1/sqrt(fan_in))), member i from ``generators[i]``."""
        with torch.no_grad():
            for row, generator in zip(self.flat, generators, strict=True):
                offset = 0
                for fan_in, fan_out in pairwise(self.spec.sizes):
                    bound = 1.0 / math.sqrt(fan_in)
                    numel = (fan_in + 1) * fan_out  # weights then biases
                    values = torch.rand(numel, generator=generator) * (2 * bound) - bound
                    row[offset : offset + numel] = values.to(row.device)
                    offset += numel
        return self

    def layers(self, flat: torch.Tensor) -> Layers:
        """(weight, bias) views of a (count, numel) parameter tensor."""
        views, offset = [], 0
        for a, b in self.spec.shapes:
            views.append(flat[:, offset : offset + a * b].view(-1, a, b))
            offset += a * b
        return list(zip(views[0::2], views[1::2], strict=True))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, Cache]:
        """x: (count, batch, in) -> (count, batch, out), and the cache for ``backward``."""
        inputs = []
        for i, (weight, bias) in enumerate(self.views):
            inputs.append(x)
            x = torch.baddbmm(bias, x, weight)
            if i < len(self.views) - 1:
                x = torch.relu(x)
        return x, Cache(inputs)

    def backward(self, cache: Cache, grad_out: torch.Tensor, grad_flat: torch.Tensor | None = None,
                 param_rows: slice = slice(None), input_rows: slice | None = None) -> torch.Tensor | None:  # fmt: skip
        """Backpropagate ``grad_out`` (dLoss/doutput, (count, batch, out)).

        The parameter gradient, from the batch rows ``param_rows`` only, is written into
        ``grad_flat`` (count, numel) when given. dLoss/dinput of the rows ``input_rows`` is
        returned when asked for. Restricting rows lets one pass serve two losses: one that
        trains these weights and one that only needs gradients through them.
        """
        grads: list[torch.Tensor] = []
        g = grad_out
        for i in range(len(self.views) - 1, -1, -1):
            weight = self.views[i][0]
            x = cache.inputs[i]
            if grad_flat is not None:
                g_rows = g[:, param_rows]
                grads.append(g_rows.sum(1, keepdim=True).flatten(1))
                grads.append(torch.bmm(x[:, param_rows].transpose(1, 2), g_rows).flatten(1))
            if i > 0:  # x = relu(previous pre-activation): pass gradient where x > 0
                g = torch.ops.aten.threshold_backward(torch.bmm(g, weight.transpose(1, 2)), x, 0.0)
            elif input_rows is not None:
                g = torch.bmm(g[:, input_rows], weight.transpose(1, 2))
        if grad_flat is not None:
            torch.cat(grads[::-1], dim=1, out=grad_flat)
        return g if input_rows is not None else None


def forward(layers: Layers, x: torch.Tensor) -> torch.Tensor:
    """Forward pass only, for acting: x (count, batch, in) -> (count, batch, out)."""
    for i, (weight, bias) in enumerate(layers):
        x = torch.baddbmm(bias, x, weight)
        if i < len(layers) - 1:
            x = torch.relu(x)
    return x
