# Beyond the assignments: the MBPO paper's model-free baseline beside halfcheetah_v5_mbpo_paper,
# SAC with the same networks and settings, one update per real step, on real data only, for
# the same 100,000 steps.
base: halfcheetah_v5_mbpo_paper
name: halfcheetah_v5_sac
mbpo_rollout_length: 0
sac_updates_per_step: 1
mbpo_real_ratio: 1.0
