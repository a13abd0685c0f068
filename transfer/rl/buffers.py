"""Replay buffer for a population of learners: one ring buffer per member, sampled together."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rewards import storage

FIELDS = ("observations", "actions", "rewards", "next_observations", "terminated")


@dataclass(frozen=True)
class Batch:
    """A minibatch for N learners: every tensor is (N, batch, ...)."""

    observations: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_observations: torch.Tensor
    terminated: torch.Tensor


class ReplayBuffer:
    """``members`` ring buffers of ``capacity`` transitions; the stored reward is the env's.

    ``learned`` holds a second reward per transition, written by ``relabel`` from a learned
    reward: computed once per stored transition (and again when the reward changes) rather than
    once per time a minibatch draws it, which, with 256 draws per env step, costs far more."""

    def __init__(self, members: int, capacity: int, obs_dim: int, act_dim: int) -> None:
        self.members, self.capacity = members, capacity
        self.observations = np.zeros((members, capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((members, capacity, act_dim), dtype=np.float32)
        self.rewards = np.zeros((members, capacity), dtype=np.float32)
        self.next_observations = np.zeros((members, capacity, obs_dim), dtype=np.float32)
        self.terminated = np.zeros((members, capacity), dtype=np.float32)
        self.learned = np.zeros((members, capacity), dtype=np.float32)
        self.position = 0  # members add in lockstep, one transition each per env step
        self.size = 0
        # Torch views of the same memory with members and slots flattened: one gather per field.
        self._tables = {
            name: torch.from_numpy(getattr(self, name)).flatten(0, 1) for name in FIELDS
        }
        self._member_offsets = torch.arange(members)[:, None] * capacity
        self._learned_table = torch.from_numpy(self.learned).flatten()

    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
    ) -> None:
        """Add one transition per member; arrays have a leading (members,) dimension."""
        i = self.position
        self.observations[:, i] = obs
        self.actions[:, i] = actions
        self.rewards[:, i] = rewards
        self.next_observations[:, i] = next_obs
        self.terminated[:, i] = terminated
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_index(
        self, batch_size: int, generators: Sequence[torch.Generator], newest_left_out: int = 0
    ) -> torch.Tensor:
        """Uniform minibatch slots, (members, batch_size) int64; member i's come from
        ``generators[i]`` alone. The ``newest_left_out`` most recent transitions are not drawn
        (those not yet relabelled): draws r count from the oldest stored slot."""
        high = self.size - newest_left_out
        if high <= 0:
            raise ValueError(
                f"no transitions to sample: {self.size} stored, {newest_left_out} left out"
            )
        if len(generators) == 1:
            draws = torch.randint(0, high, (1, batch_size), generator=generators[0])
        else:
            draws = torch.stack(
                [torch.randint(0, high, (batch_size,), generator=g) for g in generators]
            )
        oldest = (self.position - self.size) % self.capacity  # 0 until the buffer wraps
        return (draws + oldest) % self.capacity if oldest else draws

    def batch(self, index: torch.Tensor, device: torch.device | str = "cpu") -> Batch:
        """The transitions at ``index`` (members, batch_size), as from ``sample_index``."""
        members, batch_size = index.shape
        rows = (index + self._member_offsets).flatten()

        def take(name: str) -> torch.Tensor:
            table = self._tables[name]  # one row per stored transition of every member
            picked = table.index_select(0, rows).view(members, batch_size, *table.shape[1:])
            return picked.to(device, non_blocking=True)

        return Batch(*(take(name) for name in FIELDS))

    def rows(self, start: int, stop: int) -> Batch:
        """Slots [start, stop) of every member, as views of the buffer's memory."""
        return Batch(*(torch.from_numpy(getattr(self, name)[:, start:stop]) for name in FIELDS))

    def relabel_newest(self, reward_fn, count: int) -> None:
        """``learned`` of the ``count`` most recently added slots (across the wrap), in one call
        per contiguous run."""
        start = (self.position - count) % self.capacity
        if start + count <= self.capacity:
            self.relabel(reward_fn, start, start + count)
        else:
            self.relabel(reward_fn, start, self.capacity)
            self.relabel(reward_fn, 0, start + count - self.capacity)

    def relabel(self, reward_fn, start: int, stop: int, chunk: int = 65_536) -> None:
        """``learned`` of slots [start, stop) from ``reward_fn(Batch) -> (members, rows)``, in
        chunks whose bounds are fixed multiples of ``chunk``: the same slots are computed with
        the same shapes whenever they are relabelled (bit-for-bit resumes)."""
        with torch.no_grad():
            for first in range(start, stop, chunk):
                last = min(stop, (first // chunk + 1) * chunk)
                rewards = reward_fn(self.rows(first, last)).detach().reshape(self.members, -1)
                self.learned[:, first:last] = rewards.to("cpu", torch.float32).numpy()

    def learned_rewards(self, index: torch.Tensor) -> torch.Tensor:
        """``learned`` at ``index`` (members, batch_size) -> (members, batch_size)."""
        return self._learned_table.index_select(0, (index + self._member_offsets).flatten()).view(
            index.shape
        )

    def sample(
        self,
        batch_size: int,
        generators: Sequence[torch.Generator],
        device: torch.device | str = "cpu",
    ) -> Batch:
        """Uniform minibatch; member i's indices come from ``generators[i]`` alone."""
        return self.batch(self.sample_index(batch_size, generators), device)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name)[:, : self.size] for name in FIELDS}

    def save(self, path: Path) -> str:
        """Write the filled part, streamed (no copy of GBs); returns the file's sha256."""
        return storage.save_arrays(
            path, self.state_dict(), {"position": self.position, "size": self.size}
        )

    def load(self, path: Path, sha256: str | None = None) -> None:
        """Read ``save``'s file straight into this buffer's arrays."""
        meta = storage.load_arrays_into(
            path,
            sha256,
            lambda meta: {name: getattr(self, name)[:, : int(meta["size"])] for name in FIELDS},
        )
        self.position, self.size = int(meta["position"]), int(meta["size"])
