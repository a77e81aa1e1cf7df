# The SAC settings of Problem 6 (clipped double Q), run model-free: rollout length 0. The
# reference code's cheetah config leaves the networks at its SAC defaults: actor and critics of
# 3 hidden layers of 128 units, the entropy term in the backup (always, in mbrl_lib's SAC).
name: sac_halfcheetah_clipq
algorithm: mbpo
env_id: mbrl_lib/HalfCheetah-v0
num_iters: 10
initial_batch_size: 5000
batch_size: 5000
num_eval_trajectories: 10
sac_num_critics: 2
sac_backup: min
sac_discount: 0.99
sac_tau: 0.005
sac_temperature: 0.05
sac_learn_temperature: false
sac_batch_size: 1500
sac_updates_per_iter: 5000
sac_num_layers: 3
sac_hidden_size: 128
mbpo_rollout_length: 0
