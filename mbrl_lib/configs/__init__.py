"""Experiment configs: the typed schema (:mod:`~mbrl_lib.configs.schema`) and, beside it, the
shipped YAML files, one per experiment of the assignments and beyond (``mbrl configs`` lists
them)."""

from mbrl_lib.configs.schema import (
    CONFIG_DIR,
    ConfigError,
    ExperimentConfig,
    load_config,
    make_config,
    parse_override,
    save_config,
    shipped_configs,
)

__all__ = ["CONFIG_DIR", "ConfigError", "ExperimentConfig", "load_config", "make_config", "parse_override",
           "save_config", "shipped_configs"]
