"""Reuse a registry reward for a new task: a Gymnasium wrapper that swaps the reward.

``LearnedReward(env, "name@3")`` returns the learned reward as the step reward and keeps the
environment's own reward in ``info["true_reward"]``, so any library's learner (Stable-Baselines3,
CleanRL, ...) trains on the learned reward while the true one stays measurable.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from rewards.nets import RewardNet
from rewards.registry import Artifact, Registry


class IncompatibleRewardError(ValueError):
    """The reward reads observations (or actions) that this environment does not produce."""


def check_compatible(
    metadata: dict[str, Any], observation_space: gym.Space, action_space: gym.Space
) -> None:
    """Raise ``IncompatibleRewardError`` unless the reward's inputs fit these spaces."""
    source = metadata["source_env"]
    obs_shape = tuple(getattr(observation_space, "shape", ()) or ())
    if obs_shape != tuple(source["observation_shape"]):
        raise IncompatibleRewardError(
            f"reward {metadata['name']}@{metadata['version']} reads observations of shape "
            f"{tuple(source['observation_shape'])} (from {source['id']}); this environment's are {obs_shape}"
        )
    if metadata["inputs"] == "state_action":
        act_shape = tuple(getattr(action_space, "shape", ()) or ())
        if act_shape != tuple(source["action_shape"]):
            raise IncompatibleRewardError(
                f"reward {metadata['name']}@{metadata['version']} is r(s, a) with actions of shape "
                f"{tuple(source['action_shape'])}; this environment's are {act_shape}"
            )


class LearnedReward(gym.Wrapper):
    """Replace the step reward with a learned r(s) (of the state the action is taken in) or r(s, a)."""

    def __init__(
        self, env: gym.Env, reward: str | Artifact, registry: Registry | None = None
    ) -> None:
        super().__init__(env)
        artifact = reward if isinstance(reward, Artifact) else (registry or Registry()).load(reward)
        check_compatible(artifact.metadata, env.observation_space, env.action_space)
        self.artifact: Artifact = artifact
        self.net: RewardNet = artifact.net.eval()
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        obs, true_reward, terminated, truncated, info = self.env.step(action)
        with torch.no_grad():
            state = torch.as_tensor(self._obs, dtype=torch.float32)
            act = torch.as_tensor(np.asarray(action), dtype=torch.float32)
            learned = float(
                self.net(state, act if self.net.spec.inputs == "state_action" else None)
            )
        self._obs = obs
        return obs, learned, terminated, truncated, {**info, "true_reward": float(true_reward)}
