"""Agents: Soft Actor-Critic and the MBPO pieces that feed it model rollouts.

>>> from mbrl_lib.agents import SACAgent, SACConfig
>>> agent = SACAgent(obs_dim=3, act_dim=1, act_low=[-2.0], act_high=[2.0], config=SACConfig(), seed=0)
"""

from mbrl_lib.agents.mbpo import ROLLOUT_LENGTHS, branch_rollouts, mixed_batch
from mbrl_lib.agents.sac import QEnsemble, SACAgent, SACConfig, TanhGaussianActor, squashed_log_prob
from mbrl_lib.data.model_buffer import ModelReplayBuffer  # kept here too: it was here first

__all__ = [
    "SACConfig",
    "SACAgent",
    "QEnsemble",
    "TanhGaussianActor",
    "squashed_log_prob",
    "ROLLOUT_LENGTHS",
    "ModelReplayBuffer",
    "branch_rollouts",
    "mixed_batch",
]
