"""Running one experiment: typed configs, the run folder (checkpoints, logs, one writer,
provenance), time budgets, the checks before a run, fingerprints, and the runner that drives an
algorithm (:mod:`mbrl_lib.algorithms`) through its iterations. Campaigns of many runs are
:mod:`mbrl_lib.campaign`'s."""

from mbrl_lib.configs import ConfigError, ExperimentConfig, load_config, shipped_configs
from mbrl_lib.experiments.runner import run_experiment

__all__ = ["ConfigError", "ExperimentConfig", "load_config", "shipped_configs", "run_experiment"]
