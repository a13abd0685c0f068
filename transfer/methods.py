"""The methods' names (``--method``) and how reports label them; the classes are in
``transfer.learners.METHODS`` (kept apart so that reports need not import the learners)."""

METHOD_LABELS = {
    "ml_irl": "ML-IRL",
    "f_irl": "f-IRL",
    "airl": "AIRL",
    "iq_learn": "IQ-Learn",
    "gail": "GAIL",
    "bc": "BC",
}
#: Methods that learn a policy only: data transfer, no reward to export.
POLICY_ONLY = {"bc"}


#: The destination SAC of each read-out of a learned reward (``transfer.learners.base.READOUTS``):
#: its stage's name without the number, and its label.
REWARD_READOUTS = {
    "last": ("sac_learned_reward", "SAC on the learned reward"),
    "average": (
        "sac_average_reward",
        "SAC on the learned reward averaged over its last iterations",
    ),
    "standardized": ("sac_standardized_reward", "SAC on the standardized learned reward"),
    "closest": (
        "sac_closest_reward",
        "SAC on the reward whose agent came closest to the expert's states",
    ),
    "oracle": ("sac_oracle_reward", "SAC on the oracle-selected reward (picked by true return)"),
}


def stage_label(stage: str) -> str | None:
    """What a pipeline stage's policies are, from its name without the number (``ml_irl_destination``)."""
    fixed = dict(REWARD_READOUTS.values()) | {"sac_true_reward": "SAC on the true reward"}
    if stage in fixed:
        return fixed[stage]
    method, _, where = stage.rpartition("_")
    return (
        f"{METHOD_LABELS[method]} agent"
        if where == "destination" and method in METHOD_LABELS
        else None
    )


def readouts(kind: str, method: str, rewards: list[str] = ("last",)) -> dict[str, str]:
    """The read-outs of a run of ``kind`` (stage name without its number -> label); the first
    is the headline. ``rewards``: a reward transfer's read-outs of its learned reward."""
    if kind == "reward_transfer":
        return dict(REWARD_READOUTS[r] for r in rewards)
    return {
        f"{method}_destination": f"{METHOD_LABELS[method]} agent",
        "closest": f"{METHOD_LABELS[method]} agent closest to the expert's states",
        "sac_learned_reward": "SAC retrained on the learned reward",
    }
