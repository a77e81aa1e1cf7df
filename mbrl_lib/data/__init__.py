"""Data: one typed batch and one buffer interface (:mod:`~mbrl_lib.data.batch`) for the real
data's replay buffer (numpy) and the model rollouts' (torch), their compact storage, and episode
collection over vector environments."""

from mbrl_lib.data.batch import FIELDS, Batch, TransitionBuffer
from mbrl_lib.data.buffer import ReplayBuffer
from mbrl_lib.data.collect import CollectResult, RandomPolicy, collect_episodes, make_vector_env
from mbrl_lib.data.model_buffer import ModelReplayBuffer

__all__ = ["FIELDS", "Batch", "CollectResult", "ModelReplayBuffer", "RandomPolicy", "ReplayBuffer",
           "TransitionBuffer", "collect_episodes", "make_vector_env"]
