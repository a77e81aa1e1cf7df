# The first assignment (CS294-112 HW4, 2017), experiment 1: fit the dynamics model on the
# random data alone and control the cheetah with MPC. Our iteration 0 collects the 10 random
# paths and fits; iteration 1 runs 10 MPC paths with that model: their returns are the
# experiment's result (the settings are experiment 2's, halfcheetah_2017_onpolicy).
base: halfcheetah_2017_onpolicy
name: halfcheetah_2017_random
num_iters: 2
