"""SAC updates by the C++ kernel (``sac_native.cpp``): its arguments and their checks.

The kernel gathers each minibatch from the replay buffer's tables itself, computes the same
gradients as ``SAC.compute_gradients``, takes the Adam step and moves the target critics, all
through raw pointers, for a block of U updates in one call. ``NativeUpdate`` fills in once what stays put between updates (sizes,
settings, the buffers, parameters and optimizer state it reads and writes) and refuses, as a
Python error, any per-update input that the kernel would read out of bounds or misread.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from transfer.rl import native
from transfer.rl.policy import LOG_STD_MAX, LOG_STD_MIN

if TYPE_CHECKING:
    from transfer.rl.sac import SAC

METRICS = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy")


class NativeUpdate:
    """The kernel bound to one agent; call it with U minibatches' slots, rewards and noise.

    Raises RuntimeError when the kernel cannot be built or loaded (the caller falls back)."""

    def __init__(self, agent: SAC) -> None:
        kernel = native.load(Path(__file__).with_name("sac_native.cpp")).sac_update
        kernel.argtypes, kernel.restype = [ctypes.c_void_p] * 3, None
        cfg, buf, opt = agent.config, agent.buffer, agent.optimizer
        self.agent, self.kernel = agent, kernel
        self.dims = np.array(
            [
                agent.n,
                cfg.batch_size,
                agent.obs_dim,
                agent.act_dim,
                buf.capacity,
                0,  # threads, set per call
                0,  # updates, set per call
                len(cfg.hidden),
                *cfg.hidden,
            ],
            np.int64,
        )
        # The optimizer's segments are [actors | critics | log_alpha], as the kernel's.
        self.reals = np.array(
            [
                cfg.gamma,
                agent.target_entropy,
                LOG_STD_MIN,
                LOG_STD_MAX,
                *(lr for _, lr in opt.segments),
                *opt.betas,
                opt.eps,
                cfg.tau,
            ]
        )
        arrays = (ctypes.c_void_p * 15)()
        for i, table in enumerate(
            (buf.observations, buf.actions, buf.rewards, buf.next_observations, buf.terminated),
            start=1,
        ):
            arrays[i] = table.ctypes.data
        arrays[8], arrays[9] = agent.params.data_ptr(), agent.critic_target.flat.data_ptr()
        arrays[10] = agent.grad.data_ptr()
        for i, tensor in enumerate((opt.exp_avg, opt.exp_avg_sq, opt.step_count), start=12):
            arrays[i] = tensor.data_ptr()
        self.arrays = arrays

    def check(self, index: torch.Tensor, rewards: torch.Tensor | None, noise: torch.Tensor) -> None:
        """The kernel trusts its pointers: refuse what it would read out of bounds or misread."""
        agent = self.agent
        if index.dim() != 3 or len(index) == 0:
            raise ValueError(
                f"SAC kernel: index must be (updates, learners, batch) for at least one update, "
                f"got shape {tuple(index.shape)}"
            )
        n, batch, updates = agent.n, agent.config.batch_size, len(index)
        expected = (
            (index, torch.int64, (updates, n, batch), "index"),
            (noise, torch.float32, (updates, 2, n, batch, agent.act_dim), "noise"),
        )
        if rewards is not None:
            expected += ((rewards, torch.float32, (updates, n, batch), "rewards"),)
        for tensor, dtype, shape, name in expected:
            if (
                tensor.dtype != dtype
                or tuple(tensor.shape) != shape
                or not tensor.is_contiguous()
                or tensor.is_cuda
            ):
                raise ValueError(
                    f"SAC kernel: {name} must be a contiguous CPU {dtype} tensor of shape {shape}, "
                    f"got {tensor.dtype} {tuple(tensor.shape)}"
                )
        if int(index.min()) < 0 or int(index.max()) >= agent.buffer.size:
            raise ValueError(
                f"SAC kernel: minibatch slots outside the {agent.buffer.size} stored transitions"
            )

    def __call__(
        self, index: torch.Tensor, rewards: torch.Tensor | None, noise: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """``len(index)`` updates of every learner, in order; ``rewards`` None means the stored
        ones. Returns the last update's per-learner losses, temperature and entropy, as
        ``SAC.compute_gradients``."""
        rewards = None if rewards is None else rewards.contiguous()
        self.check(index, rewards, noise)
        metrics = torch.empty(len(METRICS), self.agent.n)
        arrays = self.arrays
        arrays[0], arrays[6] = index.data_ptr(), None if rewards is None else rewards.data_ptr()
        arrays[7], arrays[11] = noise.data_ptr(), metrics.data_ptr()
        self.dims[5], self.dims[6] = torch.get_num_threads(), len(index)
        self.kernel(self.dims.ctypes.data, self.reals.ctypes.data, arrays)
        return dict(zip(METRICS, metrics, strict=True))
