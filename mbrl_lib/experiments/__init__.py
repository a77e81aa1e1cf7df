"""Running one experiment: the run folder (checkpoints, logs, one writer), git provenance, time
budgets and pace, the checks before a run, behavioural fingerprints, and the runner that drives
an algorithm (:mod:`mbrl_lib.algorithms`) through its iterations. The typed configs are
:mod:`mbrl_lib.configs` (re-exported here); campaigns of many runs are :mod:`mbrl_lib.campaign`'s."""

from mbrl_lib.configs import ConfigError, ExperimentConfig, load_config, shipped_configs
from mbrl_lib.experiments.runner import run_experiment

__all__ = ["ConfigError", "ExperimentConfig", "load_config", "shipped_configs", "run_experiment"]
