"""Scoring policies with the true and a learned reward (``transfer.agreement``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from envs.ant import state_reward
from rewards.nets import RewardNet, RewardSpec
from transfer.analysis.agreement import kendall_tau, score, step_correlation
from transfer.common.rollouts import rollout


def velocity_reward(scale: float = 1.0, shift: float = 0.0) -> RewardNet:
    """r(s) = scale * (torso x-velocity) + shift: a linear reward, no hidden layer, no clamp."""
    spec = RewardSpec(inputs="state", obs_dim=111, act_dim=8, hidden=(), clamp=None)
    weight = torch.zeros(111, 1)
    weight[13, 0] = scale
    return RewardNet(spec, [weight], [torch.tensor([shift])])


def random_policy(seed: int):
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1, 1, 8)


def test_score_scores_every_visited_state_with_both_rewards() -> None:
    nets = [velocity_reward(), velocity_reward(scale=-2.0, shift=1.0)]
    scores = score(random_policy(0), nets, "custom_ant", episodes=2, seed=7)
    assert scores.true_rewards.shape == (1000,) and scores.learned_rewards.shape == (2, 1000)
    np.testing.assert_array_equal(scores.episode, np.repeat([0, 1], 500))
    # The same episodes again (same resets, same actions): the learned reward of each step is the
    # velocity in that step's observation, and the true reward is the env's.
    steps = list(rollout(random_policy(0), "custom_ant", 2, seed=7))
    velocity = np.array([obs[13] for _, obs, *_ in steps])
    true = np.array([reward for *_, reward, _ in steps])
    np.testing.assert_allclose(scores.learned_rewards[0], velocity, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        scores.learned_rewards[1], 1.0 - 2.0 * velocity, rtol=1e-5, atol=1e-5
    )
    np.testing.assert_allclose(scores.true_rewards, true)
    assert scores.true_return == pytest.approx(true.sum() / 2)
    assert scores.learned_returns == pytest.approx(
        [velocity.sum() / 2, (1 - 2 * velocity).sum() / 2], rel=1e-5
    )
    # The true reward's state part is velocity minus small costs: strongly correlated with r_0,
    # anti-correlated with r_1, and correlation ignores shift and scale.
    c0, c1 = (step_correlation(scores.true_rewards, r) for r in scores.learned_rewards)
    assert c0 > 0.9 and c1 == pytest.approx(-c0)
    states = np.array([obs for _, obs, *_ in steps])
    assert step_correlation(state_reward(states), velocity) > 0.99


def test_state_action_rewards_see_the_actions() -> None:
    spec = RewardSpec(inputs="state_action", obs_dim=111, act_dim=8, hidden=(), clamp=None)
    weight = torch.zeros(119, 1)
    weight[111:, 0] = 1.0  # r(s, a) = sum of the action
    net = RewardNet(spec, [weight], [torch.zeros(1)])
    scores = score(lambda obs: np.full(8, 0.5), [net], "custom_ant", episodes=1, seed=0)
    np.testing.assert_allclose(scores.learned_rewards, 4.0)


def test_kendall_tau_counts_agreeing_pairs() -> None:
    assert kendall_tau([1, 2, 3, 4], [10, 20, 30, 40]) == 1.0
    assert kendall_tau([1, 2, 3, 4], [4, 3, 2, 1]) == -1.0
    assert kendall_tau([1, 2, 3], [1, 3, 2]) == pytest.approx(1 / 3)  # 2 of 3 pairs agree
    assert np.isnan(kendall_tau([1.0], [2.0]))
    assert np.isnan(step_correlation(np.ones(5), np.arange(5.0)))


def test_diagnosis_says_whether_the_reward_or_the_optimiser_failed_each_seed() -> None:
    from transfer.analysis.agreement import diagnosis

    def policy(label: str, seed: int, true: float, learned: list[float]) -> dict:
        return {"policy": label, "seed": seed, "true_return": true, "learned_returns": learned}

    mine, truth = "SAC on the learned reward", "SAC on the true reward"
    result = {
        "rewards": ["r0@1", "r1@1", "r2@1"],  # one reward per seed, in the members' order
        "policies": [
            policy(mine, 5, 95.0, [1.0, 0.0, 0.0]),  # within 0.9 of its ground truth
            policy(mine, 3, 40.0, [0.0, 9.0, 0.0]),  # short; reward 1 pays the better one more
            policy(mine, 4, 40.0, [0.0, 0.0, 9.0]),  # short; reward 2 pays its own more
            policy(truth, 5, 100.0, [0.0, 0.0, 0.0]),
            policy(truth, 3, 100.0, [0.0, 12.0, 0.0]),
            policy(truth, 4, 100.0, [0.0, 0.0, 8.0]),
        ],
    }
    verdicts = {v["seed"]: v["verdict"] for v in diagnosis(result)}
    assert verdicts == {5: "reached", 3: "optimiser", 4: "reward"}
    result["rewards"] = ["one@1"]  # one reward for every seed (a control): its column is 0
    assert diagnosis(result)[1]["learned_returns"] == [0.0, 0.0]
