# Problem 6: MBPO on the cheetah. --set mbpo_rollout_length=0 (SAC), 1 (Dyna-style), 10 (MBPO).
# Expected at rollout length 10: about 700 or more.
base: sac_halfcheetah_clipq
name: halfcheetah_mbpo
num_layers: 2
hidden_size: 250
num_agent_train_steps_per_iter: 1500   # gradient steps of the DYNAMICS MODEL per iteration (the assignment's name says agent)
mbpo_rollout_length: 10
# the reference's rollouts: the ensemble's mean, one rollout before every SAC update
mbpo_rollout_member: mean
mbpo_rollout_chunk: 1
