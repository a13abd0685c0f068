"""Adam on one flat parameter tensor, made of consecutive segments with their own step sizes.

Every parameter of a population of learners (actors, critics, temperatures) lives in one
buffer, so a whole optimizer step is one fused kernel per run of equal step sizes (one in all
with the default rates) instead of one per tensor. Same update as ``torch.optim.Adam``
(Kingma and Ba 2015, bias-corrected, no weight decay); it runs on ``torch._fused_adam_``, the
kernel behind ``torch.optim.Adam(fused=True)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch


class FlatAdam:
    def __init__(
        self,
        params: torch.Tensor,
        segments: Sequence[tuple[int, float]],
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        """``segments``: (size, step size) of consecutive parts of ``params``, in order."""
        if params.dim() != 1 or sum(size for size, _ in segments) != params.numel():
            raise ValueError("the segments must cover the flat parameter tensor exactly")
        self.params, self.segments, self.betas, self.eps = params, list(segments), betas, eps
        self.exp_avg = torch.zeros_like(params)
        self.exp_avg_sq = torch.zeros_like(params)
        self.step_count = torch.zeros((), dtype=torch.float32, device=params.device)
        merged: list[list] = []  # [start, size, lr], neighbours with equal rates joined
        start = 0
        for size, lr in segments:
            if merged and merged[-1][2] == lr:
                merged[-1][1] += size
            elif size:
                merged.append([start, size, float(lr)])
            start += size
        self.groups = [(slice(s, s + size), lr) for s, size, lr in merged]

    @property
    def steps(self) -> int:
        return int(self.step_count)

    @torch.no_grad()
    def step(self, grad: torch.Tensor) -> None:
        self.step_count += 1
        beta1, beta2 = self.betas
        for part, lr in self.groups:
            torch._fused_adam_(
                [self.params[part]],
                [grad[part]],
                [self.exp_avg[part]],
                [self.exp_avg_sq[part]],
                [],
                [self.step_count],
                lr=lr,
                beta1=beta1,
                beta2=beta2,
                weight_decay=0.0,
                eps=self.eps,
                amsgrad=False,
                maximize=False,
            )

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {
            "exp_avg": self.exp_avg,
            "exp_avg_sq": self.exp_avg_sq,
            "steps": torch.tensor(self.steps),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
        self.step_count.fill_(int(state["steps"]))
