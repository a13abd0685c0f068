"""The learners: each method in its own file on the shared SAC (``transfer.rl``).

``METHODS`` maps a method's name (``--method``) to its class; every class keeps the ``Learner``
protocol of ``transfer.learners.base``, and those that learn a reward share ``RewardLearner``.
"""

from transfer.learners.airl import AIRL
from transfer.learners.base import Learner, RewardLearner
from transfer.learners.bc import BC
from transfer.learners.config import LearnerConfig
from transfer.learners.f_irl import FIRL
from transfer.learners.gail import GAIL
from transfer.learners.iq_learn import IQLearn
from transfer.learners.ml_irl import MLIRL

METHODS: dict[str, type] = {cls.method: cls for cls in (MLIRL, FIRL, AIRL, IQLearn, GAIL, BC)}

__all__ = [
    "AIRL",
    "BC",
    "FIRL",
    "GAIL",
    "METHODS",
    "MLIRL",
    "IQLearn",
    "Learner",
    "LearnerConfig",
    "RewardLearner",
]
