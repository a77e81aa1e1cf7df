# Problem 1 of the second assignment: fit the dynamics model to random cheetah data only.
# Expected: training loss below 0.2 by step 500.
name: halfcheetah_0_iter
env_id: mbrl_lib/HalfCheetah-v0
num_layers: 1
hidden_size: 32
num_iters: 1
initial_batch_size: 20000
num_agent_train_steps_per_iter: 500   # gradient steps of the DYNAMICS MODEL per iteration (the assignment's name says agent)
num_eval_trajectories: 0
