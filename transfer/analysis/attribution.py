"""Which state entries make a learned reward disagree with the true one.

On states s that policies visit in the destination, take the learned reward r and the state part
of the true reward t (``envs.ant.state_reward``: forward velocity, contact cost, flip penalty),
each standardized over those states, and their disagreement d(s) = z_r(s) - z_t(s). To first
order the learned reward's change from a reference state x0 (the expert's mean state) splits
over the entries (gradient x input):

    r(s) - r(x0) ~ sum_j a_j(s),    a_j(s) = dr/ds_j(s) (s_j - x0_j).

Entry j's share of the disagreement is cov(a_j, d) / sum_k cov(a_k, d): the entries with large
shares are those through which the learned reward moves with its disagreement, i.e. what it
reads that the true reward does not (or reads the other way). Shares are summed over groups of
entries by body part and leg (``GROUPS``) for a table a reader can take in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from envs.ant import OBSERVATION_NAMES, state_reward
from rewards.nets import RewardNet


def _groups() -> dict[str, list[int]]:
    names = list(OBSERVATION_NAMES)
    groups = {
        "torso height, orientation": list(range(5)),
        "torso linear velocity": [13, 14, 15],
        # How the body rocks and turns as it moves, apart from where it goes: a reward can pay
        # the one for the other (a gait that rocks without running).
        "torso angular velocity": [16, 17, 18],
    }
    for leg in range(1, 5):
        groups[f"leg {leg} joints (hip_{leg}, ankle_{leg}: angle, velocity)"] = [
            i
            for i, n in enumerate(names)
            if n.split("_")[:2] in (["hip", str(leg)], ["ankle", str(leg)])
        ]
    groups["contact forces, torso"] = list(range(27 + 6, 27 + 12))
    for leg in range(1, 5):
        first = 27 + 6 * (2 + 3 * (leg - 1))
        groups[f"contact forces, leg {leg} (3 bodies)"] = list(range(first, first + 18))
    groups["contact forces, world"] = list(range(27, 33))
    return groups


#: Named groups of the 111 observation entries; legs 3 and 4 are the ones Disabled-Ant cripples.
GROUPS = _groups()


@dataclass(frozen=True)
class Attribution:
    """Shares of one learned reward's disagreement with the true reward over given states."""

    correlation: float
    """Pearson correlation of learned and true state reward over the states"""
    shares: np.ndarray
    """(111,) entry shares; they sum to 1"""

    def grouped(self) -> dict[str, float]:
        return {name: float(self.shares[idx].sum()) for name, idx in GROUPS.items()}

    def top(self, k: int = 8) -> list[tuple[str, float]]:
        order = np.argsort(-np.abs(self.shares))[:k]
        return [(OBSERVATION_NAMES[i], float(self.shares[i])) for i in order]


@dataclass(frozen=True)
class PerState:
    """The quantities of the module docstring on each state, (S,) or (S, 111)."""

    z_learned: np.ndarray
    z_true: np.ndarray
    disagreement: np.ndarray
    contributions: np.ndarray  # a_j(s) on z_learned's scale

    def grouped(self) -> dict[str, np.ndarray]:
        """Each group's contribution sum_{j in group} a_j(s), (S,) per group."""
        return {name: self.contributions[:, idx].sum(1) for name, idx in GROUPS.items()}


def per_state(
    net: RewardNet,
    states: np.ndarray,
    reference: np.ndarray,
    scale_states: np.ndarray | None = None,
) -> PerState:
    """z-scores, disagreement and contributions on ``states`` (S, 111), standardized with the
    learned and true rewards' mean and std over ``scale_states`` (default: ``states``)."""
    if net.spec.inputs != "state":
        raise ValueError("attribution needs a state-only reward r(s)")
    x = torch.as_tensor(states, dtype=torch.float32).requires_grad_(True)
    r = net(x)
    (grad,) = torch.autograd.grad(r.sum(), x)
    a = (grad * (x - torch.as_tensor(reference, dtype=torch.float32))).detach().double().numpy()
    learned, true = r.detach().double().numpy(), state_reward(states).astype(np.float64)
    if scale_states is not None:
        with torch.no_grad():
            learned_ref = net(torch.as_tensor(scale_states, dtype=torch.float32)).double().numpy()
        true_ref = state_reward(scale_states).astype(np.float64)
    else:
        learned_ref, true_ref = learned, true
    z = [
        (v - ref.mean()) / ref.std() if ref.std() > 0 else np.zeros_like(v)
        for v, ref in ((learned, learned_ref), (true, true_ref))
    ]
    return PerState(z[0], z[1], z[0] - z[1], a / (learned_ref.std() or 1.0))


def attribute(net: RewardNet, states: np.ndarray, reference: np.ndarray) -> Attribution:
    """``states`` (S, 111) visited in the destination; ``reference`` (111,) e.g. the expert's
    mean state."""
    values = per_state(net, states, reference)
    a, d = values.contributions, values.disagreement
    learned, true = values.z_learned, values.z_true
    cov = ((a - a.mean(0)) * (d - d.mean())[:, None]).mean(0)
    total = cov.sum()
    correlation = (
        float(np.corrcoef(learned, true)[0, 1]) if learned.std() and true.std() else float("nan")
    )
    return Attribution(correlation, cov / total if total else np.zeros_like(cov))


def markdown(labels: Sequence[str], attributions: Sequence[Attribution]) -> str:
    """A table: one column per reward, one row per group of entries, then the top entries."""
    lines = [
        "| entries | " + " | ".join(f"`{label}`" for label in labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    grouped = [a.grouped() for a in attributions]
    for name in GROUPS:
        lines.append(f"| {name} | " + " | ".join(f"{g[name]:+.2f}" for g in grouped) + " |")
    lines.append(
        "| learned-true correlation over these states | "
        + " | ".join(f"{a.correlation:+.2f}" for a in attributions)
        + " |"
    )
    lines.append(
        "| largest single entries | "
        + " | ".join(", ".join(f"{n} {s:+.2f}" for n, s in a.top(4)) for a in attributions)
        + " |"
    )
    return "\n".join(lines)


def clamp_shares(net: RewardNet, states: dict[str, np.ndarray]) -> dict[str, tuple[float, float]]:
    """Per set of states (label -> (S, obs)): the shares of them at which the reward sits on its
    upper and on its lower output clamp. There its gradient is zero: an ML-IRL step no longer
    raises it on expert states that sit on the upper clamp, only lowers it on agent states."""
    with torch.no_grad():
        sides = {
            label: net.clamp_side(torch.as_tensor(s, dtype=torch.float32))
            for label, s in states.items()
        }
    return {
        label: (float((side > 0).float().mean()), float((side < 0).float().mean()))
        for label, side in sides.items()
    }


def clamp_markdown(labels: Sequence[str], shares: Sequence[dict[str, tuple[float, float]]]) -> str:
    """A table: one column per reward, one row per set of states, "upper / lower" shares."""
    lines = [
        "| states | " + " | ".join(f"`{label}`" for label in labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for name in shares[0]:
        lines.append(
            f"| {name} | "
            + " | ".join(f"{s[name][0]:.2f} / {s[name][1]:.2f}" for s in shares)
            + " |"
        )
    return "\n".join(lines)
