# Beyond the assignments: model-free SAC on Hopper-v5 at the environment steps of hopper_cem
# (5,000 random steps, then 5 iterations of 5,000), with the SAC settings of the second
# assignment's Problem 6 (clipped double Q, fixed temperature 0.05).
base: sac_halfcheetah_clipq
name: hopper_sac
# its runs were made with 2 x 256 networks, before sac_halfcheetah_clipq took the reference's
# 3 x 128: kept, so that they stay what this config makes
sac_num_layers: 2
sac_hidden_size: 256
env_id: Hopper-v5
num_iters: 5
