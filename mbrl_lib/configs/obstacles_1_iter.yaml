# Problem 2: one iteration (random data, fit, evaluate MPC). Expected: eval return above -70.
name: obstacles_1_iter
env_id: mbrl_lib/Obstacles-v0
num_layers: 2
hidden_size: 250
num_iters: 1
initial_batch_size: 5000
num_agent_train_steps_per_iter: 20   # gradient steps of the DYNAMICS MODEL per iteration (the assignment's name says agent)
num_eval_trajectories: 20
mpc_horizon: 10
mpc_strategy: random
