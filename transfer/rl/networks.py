"""Batched ReLU MLPs with hand-written backward passes, on flat parameter buffers.

A population of ``count`` independent networks of one shape is evaluated with one batched
product per layer: weights are (count, in, out), inputs (count, batch, in). Parameters live in
one flat (count, numel) view of a larger buffer, so one optimizer step moves every network.

Small SAC updates on a CPU are dominated by framework overhead, not arithmetic (see
``bench/sac.py``); computing gradients by hand (three products per layer) instead of through
autograd removes most of it. ``tests/test_sac.py`` checks these gradients against autograd.
Forward passes alone (acting, log-probabilities) use ``rewards.nets.mlp``, the one MLP
evaluation shared with the reward networks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import torch

from rewards.nets import Layers, matmul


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

    def hidden_forward(self, pre: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The layers after the first, from the first layer's pre-activation ``pre``
        (count, batch, hidden[0]); returns the output and each of these layers' inputs.

        The first layer is left to the caller, who may share its product between networks
        that read the same input (see ``transfer.rl.sac``)."""
        inputs, x = [], pre
        for weight, bias in self.views[1:]:
            x = torch.relu(x)
            inputs.append(x)
            x = matmul(x, weight) + bias
        return x, inputs

    def hidden_backward(
        self, inputs: list[torch.Tensor], grad_out: torch.Tensor, param_rows: slice = slice(None)
    ) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Backpropagate ``grad_out`` (dLoss/doutput) through the layers after the first.

        Returns the flattened (count, -1) gradients of these layers' parameters, in storage order,
        from the batch rows ``param_rows`` only, and dLoss/d``pre`` of every row. Restricting the
        rows lets one pass serve two losses: one that trains these weights and one that only
        needs gradients through them.
        """
        grads: list[torch.Tensor] = []
        g = grad_out
        for (weight, _), x in zip(self.views[:0:-1], inputs[::-1], strict=True):
            g_rows = g[:, param_rows]
            grads.append(g_rows.sum(1))
            grads.append(matmul(x[:, param_rows].transpose(1, 2), g_rows).flatten(1))
            g = torch.ops.aten.threshold_backward(matmul(g, weight.transpose(1, 2)), x, 0.0)
        return grads[::-1], g
