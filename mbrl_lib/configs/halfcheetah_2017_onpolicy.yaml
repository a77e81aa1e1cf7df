# The first assignment (CS294-112 HW4, 2017), experiment 2: the full loop with on-policy data
# aggregation for 15 iterations, on its own cheetah (1,000-step episodes, its planner cost).
# Its starter code's defaults: 10 random paths to start, then 10 on-policy MPC paths of 1,000
# steps per iteration; random shooting with K = 1,000 uniform sequences of H = 15; one network
# of 2 x 500 ReLU units on normalized state changes; Adam 1e-3, batch 512, 60 epochs over the
# whole dataset per iteration, warm-started. The log reports the on-policy paths' returns
# (average, std, min, max): no separate evaluation episodes.
# Our iteration 0 collects the random paths and fits the model; our iteration k >= 1 runs the
# assignment's iteration k - 1 (MPC with the model fitted on everything so far, then a refit):
# 16 of ours are its 15.
name: halfcheetah_2017_onpolicy
env_id: mbrl_lib/HalfCheetah2017-v0
num_iters: 16
initial_batch_size: 10000
batch_size: 10000
num_envs: 10
num_eval_trajectories: 0
ensemble_size: 1
num_layers: 2
hidden_size: 500
activation: relu
learning_rate: 0.001   # Adam step size of the dynamics model
train_batch_size: 512
model_train_epochs: 60
mpc_strategy: random
mpc_num_action_sequences: 1000
mpc_horizon: 15
