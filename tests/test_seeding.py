"""Named random streams keep a run's draws apart, and read-outs independent of who is beside."""

import numpy as np
import torch

from transfer.common import seeding
from transfer.common.seeding import Stream


def test_streams_are_apart_from_env_resets_sac_and_one_another():
    # Gymnasium's reset stream and SAC's own stream for a seed are default_rng(seed)
    for seed in (0, 1, 7):
        own = np.random.default_rng(seed).integers(2**31, size=8)
        draws = {s: tuple(seeding.rng(seed, s).integers(2**31, size=8)) for s in Stream}
        assert len(set(draws.values())) == len(Stream)
        assert tuple(own) not in draws.values()


def test_seed_0s_reward_net_does_not_start_from_seed_1s_sac_draws():
    from rewards.nets import RewardSpec
    from transfer.learners.population import PopulationNet

    spec = RewardSpec(inputs="state", obs_dim=4, act_dim=1, hidden=(8,))
    net = PopulationNet(spec, [0, 1], net=1)
    sac_draws = torch.rand(4 * 8, generator=torch.Generator().manual_seed(1))
    first = (net.weights[0][0] * 4**0.5 + 1) / 2  # back to U(0, 1)
    assert not torch.allclose(first.flatten(), sac_draws)
    # and a member's weights depend on its own seed alone
    alone = PopulationNet(spec, [1], net=1)
    assert torch.equal(alone.weights[0][0], net.weights[0][1])


def test_a_policy_reads_out_the_same_alone_or_beside_others():
    from transfer.experiments.stages import evaluate_policies
    from transfer.rl.sac import SAC

    agent = SAC("Pendulum-v1", [3, 5])
    both = evaluate_policies([agent.policy(0), agent.policy(1)], [3, 5], "Pendulum-v1", 1, 10)
    alone = evaluate_policies([agent.policy(1)], [5], "Pendulum-v1", 1, 10)
    assert both["stochastic"][1] == alone["stochastic"][0]
    assert both["deterministic"][1] == alone["deterministic"][0]
    # the noise is the policy's seed's: another seed's stream reads it out differently
    other = evaluate_policies([agent.policy(1)], [3], "Pendulum-v1", 1, 10)
    assert other["stochastic"][0] != alone["stochastic"][0]
