"""ML-IRL on Pendulum: the reward separates expert from agent, resumes exactly, exports to the registry."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rewards.registry import Registry
from transfer.agreement import score, step_correlation
from transfer.ml_irl import MLIRL, MLIRLConfig
from transfer.rollouts import Demonstrations, collect
from transfer.sac import SAC, SACConfig


@pytest.fixture(scope="module")
def demos() -> Demonstrations:
    torch.set_num_threads(1)
    expert = SAC(
        "Pendulum-v1", [0], SACConfig(learning_starts=1_000, buffer_size=10_000, compile=False)
    ).learn(5_000)
    return collect(expert.policy(0), "Pendulum-v1", episodes=4, seed=0)


def config(**overrides) -> MLIRLConfig:
    sac = SACConfig(learning_starts=200, buffer_size=10_000, batch_size=128, compile=False)
    return MLIRLConfig(**{"sac_steps": 400, "agent_episodes": 2, "reward_hidden": (32, 32), "reward_lr": 3e-3, "sac": sac,
                          **overrides})  # fmt: skip


def test_reward_rises_on_expert_states_and_falls_on_agent_states(demos) -> None:
    assert demos.returns.mean() > -400  # a real expert
    learner = MLIRL("Pendulum-v1", demos, [0, 1], config())
    history = []
    learner.learn(8, log=history.append)
    # The learned reward ranks expert states above those of a random policy, for every member.
    rng = np.random.default_rng(0)
    random_states = collect(
        lambda o: rng.uniform(-2, 2, 1), "Pendulum-v1", episodes=3, seed=50
    ).observations
    with torch.no_grad():
        on_expert = learner.reward(torch.from_numpy(demos.observations).expand(2, -1, -1, -1)).mean(
            (1, 2)
        )
        on_random = learner.reward(torch.from_numpy(random_states).expand(2, -1, -1, -1)).mean(
            (1, 2)
        )
    assert (on_expert > on_random + 0.1).all(), (on_expert, on_random)
    assert history[0]["reward_expert"] != history[-1]["reward_expert"]
    for record in history:
        assert len(record["agent_true_return_deterministic"]) == 2
        assert set(record) >= {"reward_loss", "reward_expert", "reward_agent", "agent_true_return",
                               "learned_true_correlation", "env_steps_per_s"}  # fmt: skip
    held_out = score(
        learner.agent.policy(0), [learner.reward_net(0)], "Pendulum-v1", episodes=2, seed=500
    )
    assert held_out.true_rewards.shape == (400,)
    assert np.isfinite(step_correlation(held_out.true_rewards, held_out.learned_rewards[0]))


def test_resume_continues_exactly(demos, tmp_path) -> None:
    learner = MLIRL("Pendulum-v1", demos, [3], config()).learn(2)
    learner.save(tmp_path / "ckpt")
    learner.learn(1)
    resumed = MLIRL.load(tmp_path / "ckpt", demos).learn(1)
    assert resumed.iteration == learner.iteration == 3
    for ours, theirs in zip(
        resumed.weights + resumed.biases, learner.weights + learner.biases, strict=True
    ):
        torch.testing.assert_close(ours, theirs, rtol=0, atol=0)
    torch.testing.assert_close(resumed.agent.params, learner.agent.params, rtol=0, atol=0)


def test_exported_reward_names_the_code_it_was_trained_with(demos, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr("transfer.ml_irl.project_commit", lambda: "a" * 40)
    learner = MLIRL("Pendulum-v1", demos, [3], config()).learn(1)
    learner.save(tmp_path / "ckpt")
    monkeypatch.setattr("transfer.ml_irl.project_commit", lambda: "b" * 40)  # resumed on newer code
    resumed = MLIRL.load(tmp_path / "ckpt", demos).learn(1)
    metadata = resumed.export(Registry(tmp_path / "registry"), "pendulum_ml_irl").metadata
    assert metadata["project_commit"] == "a" * 40  # where training started, not HEAD at export
    assert metadata["project_commits"] == ["a" * 40, "b" * 40]
    # An artifact imported elsewhere keeps that provenance.
    Registry(tmp_path / "registry").export("pendulum_ml_irl", tmp_path / "exported")
    imported = Registry(tmp_path / "other").import_(tmp_path / "exported").metadata
    assert (
        imported["project_commits"] == ["a" * 40, "b" * 40]
        and imported["project_commit"] == "a" * 40
    )


@pytest.mark.parametrize("inputs", ["state", "state_action"])
def test_exported_reward_equals_the_learned_one(demos, tmp_path, inputs: str) -> None:
    learner = MLIRL("Pendulum-v1", demos, [0, 1], config(reward_inputs=inputs)).learn(1)
    registry = Registry(tmp_path)
    artifact = learner.export(registry, "pendulum_ml_irl", member=1, metrics={"correlation": 0.1})
    loaded = registry.load(artifact.ref)
    assert loaded.metadata["inputs"] == inputs and loaded.metadata["algorithm"] == "ml_irl"
    assert loaded.metadata["source_env"]["observation_shape"] == [3]
    obs, act = torch.randn(2, 10, 3), torch.randn(2, 10, 1)
    expected = learner.reward(obs, act if inputs == "state_action" else None)[1]
    got = loaded.net(obs[1], act[1] if inputs == "state_action" else None)
    torch.testing.assert_close(got, expected.detach(), rtol=1e-6, atol=1e-6)


def test_mismatched_demonstrations_are_refused(demos) -> None:
    with pytest.raises(ValueError, match="200-step episodes"):
        MLIRL("custom_ant", demos, [0], config(sac_steps=500, agent_episodes=1))
