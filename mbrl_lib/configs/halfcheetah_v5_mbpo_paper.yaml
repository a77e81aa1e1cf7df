# Beyond the assignments: MBPO as its paper runs it (Janner et al. 2019, the HalfCheetah settings
# of its released configuration) on gymnasium's HalfCheetah-v5 with its standard reward, to
# 100,000 real steps: 5,000 steps of random actions, then 95 epochs of 1,000 steps. The paper's
# model differs in two ways kept here: a reward head (the task's reward function scores model
# transitions here; for v5 its velocity term is estimated from the observation) and per-layer
# weight decay (none here).
name: halfcheetah_v5_mbpo_paper
algorithm: mbpo_paper
env_id: HalfCheetah-v5
num_iters: 96
initial_batch_size: 5000
batch_size: 1000
num_eval_trajectories: 5
num_envs: 5
# the model: 7 Gaussian members of 4 x 200 SiLU units, the 5 best by held-out loss the elites,
# retrained every 250 real steps with a 20% held-out split of at most 5,000 rows, stopped when
# no member improved by more than 1% for 5 passes
ensemble_size: 7
num_layers: 4
hidden_size: 200
activation: silu
model_head: gaussian
learning_rate: 0.001
train_batch_size: 256
model_num_elites: 5
model_train_every: 250
model_holdout_fraction: 0.2
model_holdout_max: 5000
model_patience: 5
model_min_improvement: 0.01
# rollouts: 100,000 one-step branches after each training; the model buffer keeps one epoch's
mbpo_rollout_length: 1
mbpo_rollouts_per_train: 100000
mbpo_model_retain_epochs: 1
mbpo_rollout_member: random
# SAC: 40 updates per real step on batches of 256, 5% of them real; learned temperature with
# target entropy -3; 2 x 256 networks
mbpo_real_ratio: 0.05
sac_updates_per_step: 40
sac_batch_size: 256
sac_num_layers: 2
sac_hidden_size: 256
sac_learning_rate: 0.0003
sac_discount: 0.99
sac_tau: 0.005
sac_num_critics: 2
sac_backup: min
sac_learn_temperature: true
sac_temperature: 1.0
sac_target_entropy: -3.0
# the fused Adam kernel: the same update rule, faster (benchmarks/bench_sac.py)
sac_fused_adam: true
# SAC's matmuls on oneDNN's linear: the same function, 1.2-1.3x faster per update (bench_sac.py)
sac_linear_kernels: onednn
