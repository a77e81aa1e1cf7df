"""Registries read off one description per thing: planners by name (each built from its own config
keys through one lookup), and the tasks' tables from their specs."""

from __future__ import annotations

import dataclasses
import inspect

import pytest
import torch

from mbrl_lib.algorithms.model_fit import build_model
from mbrl_lib.algorithms.mpc import build_mpc_policy
from mbrl_lib.configs import ConfigError, ExperimentConfig, load_config
from mbrl_lib.envs import get_task
from mbrl_lib.planning import CEM, ICEM, MPPI, PLANNERS, Planner, RandomShooting, register_planner
from mbrl_lib.planning.shooting import RandomShooting as Shooting

TINY = ["mpc_num_action_sequences=16", "mpc_horizon=3", "hidden_size=8", "cem_num_elites=4"]


def _policy(strategy: str, extra: list[str] | None = None):
    cfg = load_config("obstacles_1_iter", TINY + [f"mpc_strategy={strategy}"] + (extra or []))
    task = get_task(cfg.env_id)
    model = build_model(cfg, task.obs_dim, task.act_dim, torch.device("cpu"))
    return cfg, build_mpc_policy(cfg, model, task, seed=0)


@pytest.mark.parametrize(("strategy", "cls"), [("random", RandomShooting), ("cem", CEM), ("icem", ICEM),
                                               ("mppi", MPPI)])
def test_each_strategy_builds_its_planner_from_its_own_keys(strategy, cls):
    cfg, policy = _policy(strategy, ["cem_num_iters=3", "icem_alpha=0.5", "mppi_temperature=2.0"])
    planner = policy.planner
    assert type(planner) is cls and PLANNERS[strategy] is cls and cls.name == strategy
    assert planner.num_sequences == 16 and planner.horizon == 3
    if strategy in ("cem", "icem"):
        assert planner.num_iters == 3 and planner.num_elites == 4
    if strategy == "icem":
        assert planner.alpha == 0.5
    if strategy == "mppi":
        assert planner.temperature == 2.0
    assert planner.evaluations_per_decision() >= 1


def test_the_planners_keys_are_config_keys_declared_once_beside_each_planner():
    config_keys = {f.name for f in dataclasses.fields(ExperimentConfig)}
    for cls in PLANNERS.values():
        if cls.Settings is not None:
            assert {f.name for f in dataclasses.fields(cls.Settings)} <= config_keys
    # no planner restates the shared arguments: (K, H, bounds) pass through *args, the rest **shared
    shared = set(inspect.signature(Planner.__init__).parameters) - {"self"}
    for cls in PLANNERS.values():
        params = inspect.signature(cls.__init__).parameters
        assert not shared & set(params), (cls.__name__, shared & set(params))
    assert "evaluations_per_decision" in Planner.__abstractmethods__


def test_a_planners_own_checks_run_when_the_config_is_loaded():
    with pytest.raises(ConfigError, match="mppi_temperature must be > 0"):
        load_config("obstacles_1_iter", ["mppi_temperature=0"])
    with pytest.raises(ConfigError, match=r"cem_num_elites \(20\) must not exceed mpc_num_action_sequences \(16\)"):
        load_config("obstacles_1_iter", ["mpc_num_action_sequences=16", "cem_num_elites=20"])
    with pytest.raises(ConfigError, match="mpc_strategy must be one of 'cem', 'icem', 'mppi', 'random'"):
        load_config("obstacles_1_iter", ["mpc_strategy=pso"])


def test_a_planner_registered_by_name_is_planned_with_from_a_config():
    @register_planner("every_other")
    class EveryOther(Shooting):
        """Random shooting on half the candidates (a throwaway planner of this test)."""

        @classmethod
        def from_config(cls, cfg, **shared):
            shared["num_sequences"] = max(1, shared["num_sequences"] // 2)
            return cls(**shared)

    try:
        _, policy = _policy("every_other")
        assert type(policy.planner) is EveryOther and policy.planner.num_sequences == 8
        actions = policy(torch.zeros(2, get_task("mbrl_lib/Obstacles-v0").obs_dim).numpy())
        assert actions.shape == (2, 2)
    finally:
        del PLANNERS["every_other"]
    with pytest.raises(ValueError, match="registered already"):
        register_planner("cem")(EveryOther)


def test_every_table_of_the_tasks_is_read_off_their_specs():
    import gymnasium as gym

    from mbrl_lib.campaign.provenance import code_paths
    from mbrl_lib.envs import ENV_IDS, SPECS, TASK_REVISIONS, get_task
    from mbrl_lib.experiments.git_provenance import _ROOT

    for env_id, spec in SPECS.items():
        task = get_task(env_id)
        assert (task.obs_dim, task.act_dim, task.episode_length) == (spec.obs_dims[0], spec.act_dim,
                                                                     spec.episode_length)
        assert TASK_REVISIONS[env_id] == spec.revision
        assert spec.code and all((_ROOT / path).exists() for path in spec.code)
        assert code_paths({"env_id": env_id})[: len(spec.code)] == spec.code
        if spec.entry_point:
            assert env_id in ENV_IDS and gym.spec(env_id).max_episode_steps == spec.episode_length
