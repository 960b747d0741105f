"""``expert``: the oracle upper bound (``decovln.core.expert_policy.ExpertPolicy``) as a policy plugin."""

from decovln.core.expert_policy import ExpertPolicy
from decovln.core.interfaces import POLICIES

POLICIES.register("expert")(ExpertPolicy)
