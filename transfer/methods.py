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


def stage_label(stage: str) -> str | None:
    """What a pipeline stage's policies are, from its name without the number (``ml_irl_destination``)."""
    fixed = {
        "sac_learned_reward": "SAC on the learned reward",
        "sac_true_reward": "SAC on the true reward",
        "sac_oracle_reward": "SAC on the oracle-selected reward",
    }
    if stage in fixed:
        return fixed[stage]
    method, _, where = stage.rpartition("_")
    return (
        f"{METHOD_LABELS[method]} agent"
        if where == "destination" and method in METHOD_LABELS
        else None
    )


def readouts(kind: str, method: str) -> dict[str, str]:
    """The read-outs of a run of ``kind`` (stage name without its number -> label); the first
    is the headline."""
    if kind == "reward_transfer":
        return {
            "sac_learned_reward": "SAC on the learned reward",
            "sac_oracle_reward": "SAC on the oracle-selected reward (picked by true return)",
        }
    return {
        f"{method}_destination": f"{METHOD_LABELS[method]} agent",
        "sac_learned_reward": "SAC retrained on the learned reward",
    }
