# Problem 3: the 7-DoF reacher. Expected: about -300 to -250.
name: reacher_multi_iter
env_id: mbrl_lib/Reacher7DOF-v0
num_layers: 2
hidden_size: 250
num_iters: 15
initial_batch_size: 5000
batch_size: 5000
num_agent_train_steps_per_iter: 1000   # gradient steps of the DYNAMICS MODEL per iteration (the assignment's name says agent)
num_eval_trajectories: 10
mpc_horizon: 10
mpc_strategy: random
