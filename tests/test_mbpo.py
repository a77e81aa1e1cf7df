"""Tests of the MBPO pieces: batched branch rollouts, the model buffer, mixed batches, the update step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mbrl_lib.agents import (
    ROLLOUT_LENGTHS,
    ModelReplayBuffer,
    SACAgent,
    SACConfig,
    branch_rollouts,
    mixed_batch,
)
from mbrl_lib.data import ReplayBuffer

OBS_DIM, ACT_DIM = 3, 2


class ShiftModel:
    """Test double of a dynamics ensemble: member e maps s to ``s + 0.1 * sum(a) + offsets[e]``
    (the offset on the first coordinate only), so each prediction tells which member made it."""

    def __init__(self, offsets, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, device: str = "cpu") -> None:
        self.device, self.dtype = torch.device(device), torch.float32
        self.offsets = torch.as_tensor(offsets, dtype=torch.float32, device=self.device)
        self.ensemble_size = len(offsets)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.calls: list[tuple[int, ...]] = []

    def predict_members(self, obs, act, sample=False, generator=None):
        assert obs.shape[0] == self.ensemble_size and act.shape[:-1] == obs.shape[:-1]
        self.calls.append(tuple(obs.shape))
        shift = torch.zeros_like(obs)
        shift[..., 0] = self.offsets.view(-1, *([1] * (obs.dim() - 2)))
        return obs + 0.1 * act.sum(-1, keepdim=True) + shift


class Task:
    """Test double of TaskFunctions: a reward that depends on all three arguments and a
    termination when the first coordinate exceeds ``threshold``."""

    def __init__(self, threshold: float = float("inf")) -> None:
        self.threshold = threshold

    def reward(self, obs, act, next_obs):
        return -(next_obs**2).sum(-1) + 0.5 * act.sum(-1) + obs[..., 1]

    def terminated(self, obs, act, next_obs):
        return next_obs[..., 0] > self.threshold


def known_actor(obs: torch.Tensor) -> torch.Tensor:
    """A test double of the policy: a known deterministic function of the state."""
    return torch.tanh(obs[:, :ACT_DIM] + 0.5)


def start_states(n: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(n, OBS_DIM, generator=torch.Generator().manual_seed(seed))


# ----------------------------------------------------------------------------- branch_rollouts
def test_rollouts_have_right_shapes_and_use_actor_model_and_task():
    model, task = ShiftModel([1.0, 2.0, 3.0]), Task()
    start = start_states(7)
    out = branch_rollouts(model, task, known_actor, start, length=4, generator=torch.Generator().manual_seed(0))
    assert set(out) == {"obs", "act", "rew", "next_obs", "terminated"}
    assert out["obs"].shape == (28, OBS_DIM) and out["next_obs"].shape == (28, OBS_DIM)
    assert out["act"].shape == (28, ACT_DIM) and out["rew"].shape == (28,)
    assert out["terminated"].shape == (28,) and out["terminated"].dtype == torch.bool
    assert not out["terminated"].any()
    # step-major order: the first block is the start states, each block continues the previous one
    torch.testing.assert_close(out["obs"][:7], start)
    for t in range(3):
        torch.testing.assert_close(out["obs"][7 * (t + 1) : 7 * (t + 2)], out["next_obs"][7 * t : 7 * (t + 1)])
    # the actor's actions, the task's batched reward
    torch.testing.assert_close(out["act"], known_actor(out["obs"]))
    torch.testing.assert_close(out["rew"], task.reward(out["obs"], out["act"], out["next_obs"]))
    # every next state is one member's prediction
    offset = out["next_obs"][:, 0] - out["obs"][:, 0] - 0.1 * out["act"].sum(-1)
    assert torch.isclose(offset[:, None], model.offsets[None], atol=1e-5).any(1).all()
    torch.testing.assert_close(out["next_obs"][:, 1:], out["obs"][:, 1:] + 0.1 * out["act"].sum(-1, keepdim=True))
    # one batched model call per step, the rows split over the 3 members: (3, ceil(7 / 3), obs_dim)
    assert model.calls == [(3, 3, OBS_DIM)] * 4


def test_each_rollout_gets_a_uniformly_random_member():
    model = ShiftModel([0.0, 1.0, 2.0, 3.0, 4.0])
    gen = torch.Generator().manual_seed(0)
    out = branch_rollouts(model, Task(), lambda o: torch.zeros(len(o), ACT_DIM), torch.zeros(5000, OBS_DIM), 1, gen)
    counts = torch.bincount(out["next_obs"][:, 0].round().long(), minlength=5)
    assert counts.tolist() == [1000] * 5  # balanced: each member gets an equal share of a step
    # and a single rollout (fewer rollouts than members) still sees every member, uniformly
    picks = [
        int(branch_rollouts(model, Task(), lambda o: torch.zeros(len(o), ACT_DIM), torch.zeros(1, OBS_DIM), 1, gen)
            ["next_obs"][0, 0].round())
        for _ in range(1000)
    ]
    freq = np.bincount(picks, minlength=5) / 1000
    assert np.all(np.abs(freq - 0.2) < 0.05), freq
    # a rollout's members change over time (fresh choice per step)
    long = branch_rollouts(model, Task(), lambda o: torch.zeros(len(o), ACT_DIM), torch.zeros(1, OBS_DIM), 20, gen)
    steps = (long["next_obs"][:, 0] - long["obs"][:, 0]).round().long()
    assert len(set(steps.tolist())) > 1


def test_terminated_rollouts_stop_after_the_terminal_transition():
    model, task = ShiftModel([1.0, 1.0]), Task(threshold=1.5)  # x0 grows by exactly 1 per step
    start = torch.zeros(4, OBS_DIM)
    start[:, 0] = torch.tensor([0.0, -1.0, -2.0, -3.0])
    out = branch_rollouts(model, task, lambda o: torch.zeros(len(o), ACT_DIM), start, length=4)
    # x0 = 0 ends at step 2 (x0' = 2), -1 at step 3, -2 at step 4, -3 never (x0' = 1 after 4 steps)
    assert out["obs"].shape[0] == 2 + 3 + 4 + 4
    assert int(out["terminated"].sum()) == 3
    assert torch.all(out["obs"][:, 0] <= 1.5)  # no transition starts from a terminal state
    torch.testing.assert_close(out["terminated"], out["next_obs"][:, 0] > 1.5)


def test_zero_length_returns_empty_and_bad_input_raises():
    model = ShiftModel([0.0, 1.0])
    out = branch_rollouts(model, Task(), known_actor, start_states(5), length=0)
    assert out["obs"].shape == (0, OBS_DIM) and out["act"].shape == (0, ACT_DIM) and out["rew"].shape == (0,)
    assert model.calls == []
    with pytest.raises(ValueError, match="length"):
        branch_rollouts(model, Task(), known_actor, start_states(5), length=-1)
    with pytest.raises(ValueError, match="start_obs"):
        branch_rollouts(model, Task(), known_actor, torch.zeros(5, OBS_DIM + 1), length=1)
    with pytest.raises(ValueError, match="actor_fn"):
        branch_rollouts(model, Task(), lambda o: torch.zeros(len(o), 5), start_states(5), length=1)


def test_rollouts_are_reproducible_with_a_generator():
    model = ShiftModel([0.0, 1.0, 2.0])
    outs = [branch_rollouts(model, Task(), known_actor, start_states(9), 3, torch.Generator().manual_seed(s))
            for s in (4, 4, 5)]
    assert torch.equal(outs[0]["next_obs"], outs[1]["next_obs"])
    assert not torch.equal(outs[0]["next_obs"], outs[2]["next_obs"])


def test_rollouts_with_the_real_model_and_task():
    from mbrl_lib.envs import get_task
    from mbrl_lib.models import DynamicsModel

    task = get_task("Hopper-v5")  # a task with termination
    model = DynamicsModel(task.obs_dim, task.act_dim, ensemble_size=4, hidden_sizes=(32, 32), seed=0)
    agent = SACAgent(task.obs_dim, task.act_dim, task.act_low, task.act_high, SACConfig(hidden_sizes=(32, 32)))
    start = torch.zeros(10, task.obs_dim)
    start[:, 0] = 1.25  # a healthy standing height
    out = branch_rollouts(model, task, agent.act_tensor, start, 3, torch.Generator().manual_seed(0))
    n = out["obs"].shape[0]
    assert 10 <= n <= 30 and out["next_obs"].shape == (n, task.obs_dim)
    torch.testing.assert_close(out["rew"], task.reward(out["obs"], out["act"], out["next_obs"]))
    torch.testing.assert_close(out["terminated"], task.terminated(out["obs"], out["act"], out["next_obs"]))
    assert torch.all(out["act"].abs() <= 1.0)
    # every row's next state is the prediction of one of the real ensemble's members
    every_member = model.predict(out["obs"], out["act"])  # (E, n, obs_dim)
    err = (every_member - out["next_obs"][None]).abs().amax(-1)  # (E, n)
    assert torch.all(err.min(0).values < 1e-4)


# ----------------------------------------------------------------------------- buffers
def _transitions(n: int, start: int = 0, rew: float | None = None) -> dict[str, torch.Tensor]:
    idx = torch.arange(start, start + n, dtype=torch.float32)
    return {
        "obs": idx[:, None].repeat(1, OBS_DIM),
        "act": idx[:, None].repeat(1, ACT_DIM),
        "rew": idx.clone() if rew is None else torch.full((n,), rew),
        "next_obs": idx[:, None].repeat(1, OBS_DIM) + 1,
        "terminated": torch.zeros(n, dtype=torch.bool),
    }


def test_model_buffer_is_a_fifo():
    buf = ModelReplayBuffer(OBS_DIM, ACT_DIM, capacity=5)
    assert len(buf) == 0
    with pytest.raises(ValueError, match="empty"):
        buf.sample(3)
    buf.add(_transitions(3, 0))
    buf.add(_transitions(4, 3))
    assert len(buf) == 5
    assert buf.all()["rew"].tolist() == [2.0, 3.0, 4.0, 5.0, 6.0]  # oldest two dropped
    buf.add(_transitions(8, 10))  # more than the capacity: only the newest survive
    assert buf.all()["rew"].tolist() == [13.0, 14.0, 15.0, 16.0, 17.0]
    sample = buf.sample(100, torch.Generator().manual_seed(0))
    assert sample["obs"].shape == (100, OBS_DIM) and set(sample["rew"].tolist()) <= {13.0, 14.0, 15.0, 16.0, 17.0}
    buf.add(branch_rollouts(ShiftModel([0.0]), Task(), known_actor, start_states(2), 0))  # empty: no-op
    assert len(buf) == 5
    with pytest.raises(ValueError, match="act must have shape"):
        buf.add({**_transitions(2), "act": torch.zeros(2, ACT_DIM + 1)})
    buf.clear()
    assert len(buf) == 0


def _real_buffer(n: int = 100) -> ReplayBuffer:
    buf = ReplayBuffer(OBS_DIM, ACT_DIM, 1000)
    t = _transitions(n, rew=1.0)
    buf.add_batch(*(t[k].numpy() for k in ("obs", "act", "rew", "next_obs", "terminated")))
    return buf


@pytest.mark.parametrize("ratio, n_real", [(0.25, 50), (0.05, 10), (0.0, 0), (1.0, 200)])
def test_mixed_batch_respects_the_real_ratio(ratio, n_real):
    model_buf = ModelReplayBuffer(OBS_DIM, ACT_DIM, 1000)
    model_buf.add(_transitions(100, rew=-1.0))
    batch = mixed_batch(_real_buffer(), model_buf, 200, ratio, np.random.default_rng(0), torch.Generator().manual_seed(0))
    assert batch["obs"].shape == (200, OBS_DIM) and batch["rew"].dtype == torch.float32
    assert batch["terminated"].dtype == torch.bool
    assert int((batch["rew"] == 1.0).sum()) == n_real and int((batch["rew"] == -1.0).sum()) == 200 - n_real


def test_mixed_batch_is_all_real_without_model_data():
    for model_buf in (None, ModelReplayBuffer(OBS_DIM, ACT_DIM, 10)):
        batch = mixed_batch(_real_buffer(), model_buf, 64, 0.05, np.random.default_rng(0))
        assert batch["rew"].shape == (64,) and torch.all(batch["rew"] == 1.0)
    with pytest.raises(ValueError, match="real_ratio"):
        mixed_batch(_real_buffer(), None, 64, 1.5, np.random.default_rng(0))
    with pytest.raises(ValueError, match="empty"):
        mixed_batch(ReplayBuffer(OBS_DIM, ACT_DIM, 10), None, 64, 0.5, np.random.default_rng(0))


# ----------------------------------------------------------------------------- the update step
def test_rollout_lengths_of_the_three_settings():
    assert ROLLOUT_LENGTHS == {"sac": 0, "dyna": 1, "mbpo": 10}


def _agent(seed: int = 0) -> SACAgent:
    return SACAgent(OBS_DIM, ACT_DIM, [-1, -2], [1, 2], SACConfig(hidden_sizes=(16, 16), batch_size=32), seed=seed)


def test_without_model_data_a_batch_is_all_real_as_in_model_free_sac():
    real = _real_buffer()
    empty = ModelReplayBuffer(OBS_DIM, ACT_DIM, 100)
    for model_buf in (None, empty):
        batch = mixed_batch(real, model_buf, 32, 0.05, np.random.default_rng(0))
        ref = mixed_batch(real, None, 32, 1.0, np.random.default_rng(0))
        assert all(torch.equal(batch[k], ref[k]) for k in ref)


def _branch_then_update(agent, model, model_buf, real, steps, device=None, generator=None):
    """The MBPO inner step, as MBPO.iteration runs it: branch from real states, update SAC."""
    for step in range(steps):
        start = torch.as_tensor(real.sample(20, np.random.default_rng(step))["obs"], device=device)
        with torch.no_grad():
            model_buf.add(branch_rollouts(model, Task(), agent.act_tensor, start, 10, generator))
        batch = mixed_batch(real, model_buf, 32, 0.5, np.random.default_rng(step), generator, device=device)
        metrics = agent.update(batch)
        assert len(model_buf) == 200 * (step + 1) and np.isfinite(metrics["critic_loss"])
    return metrics


def test_branching_fills_the_model_buffer_with_env_scale_actions_and_sac_learns_from_it():
    agent = _agent()
    model_buf = ModelReplayBuffer(OBS_DIM, ACT_DIM, 10_000)
    before = [p.detach().clone() for p in agent.critic.parameters()]
    m = _branch_then_update(agent, ShiftModel([0.0, 0.5]), model_buf, _real_buffer(), 3,
                            generator=torch.Generator().manual_seed(0))
    assert {"critic_loss", "actor_loss", "alpha", "entropy", "q_mean"} <= set(m)
    assert all(not torch.equal(b, p) for b, p in zip(before, agent.critic.parameters(), strict=True))
    data = model_buf.all()
    assert torch.all(data["act"][:, 0].abs() <= 1.0) and torch.all(data["act"][:, 1].abs() <= 2.0)
    assert data["act"][:, 1].abs().max() > 1.0  # the agent's env-scale actions, not [-1, 1]


@pytest.mark.gpu
def test_branch_and_update_on_cuda():
    dev = torch.device("cuda")
    agent = SACAgent(OBS_DIM, ACT_DIM, [-1, -2], [1, 2], SACConfig(hidden_sizes=(16, 16), batch_size=32),
                     device=dev, seed=0)
    model_buf = ModelReplayBuffer(OBS_DIM, ACT_DIM, 1000, device=dev)
    _branch_then_update(agent, ShiftModel([0.0, 0.5], device="cuda"), model_buf, _real_buffer(), 3,
                        device=dev, generator=torch.Generator(device=dev).manual_seed(0))
    assert model_buf.all()["obs"].device.type == "cuda"
    assert agent.act(np.zeros((4, OBS_DIM), np.float32)).shape == (4, ACT_DIM)
    resumed = SACAgent(OBS_DIM, ACT_DIM, [-1, -2], [1, 2], agent.config, device=dev, seed=1)
    resumed.load_state_dict(agent.state_dict())
    batch = mixed_batch(_real_buffer(), model_buf, 32, 0.5, np.random.default_rng(0), device=dev)
    assert resumed.update(batch) == agent.update(batch)


# ---------------------------------------------------- the reference's order of operations
def test_mean_member_rollouts_follow_the_ensembles_mean():
    model = ShiftModel([0.0, 1.0, 5.0])
    out = branch_rollouts(model, Task(), known_actor, start_states(4), 2, member="mean")
    first = start_states(4)
    act = known_actor(first)
    expected = first + 0.1 * act.sum(-1, keepdim=True)
    expected[:, 0] += 2.0                                   # the mean of the offsets 0, 1, 5
    torch.testing.assert_close(out["next_obs"][:4], expected)
    with pytest.raises(ValueError, match="member must be 'random' or 'mean'"):
        branch_rollouts(model, Task(), known_actor, start_states(4), 2, member="median")


def test_the_homework_config_gives_the_reference_order_of_operations(monkeypatch):
    """Before every SAC update: one rollout of length k from one start state of the real
    buffer, with the ensemble's mean, into the model data; then the update on a batch drawn
    from real and model data together."""
    from mbrl_lib.algorithms import mbpo as mbpo_loop
    from mbrl_lib.experiments import load_config

    k = 3
    cfg = load_config("halfcheetah_mbpo", [
        "num_iters=1", "initial_batch_size=120", "batch_size=50", "sac_updates_per_iter=7",
        "sac_batch_size=16", "num_agent_train_steps_per_iter=3", "num_eval_trajectories=1", "ep_len=30",
        "num_envs=2", "hidden_size=8", "progress=false", "num_threads=1", f"mbpo_rollout_length={k}"])
    assert (cfg.mbpo_rollout_member, cfg.mbpo_rollout_chunk, cfg.mbpo_rollouts_per_update) == ("mean", 1, 1)
    assert (cfg.sac_num_layers, cfg.sac_hidden_size, cfg.mbpo_real_ratio) == (3, 128, None)
    algo = mbpo_loop.MBPO(cfg, torch.device("cpu"))
    events, real_branch = [], mbpo_loop.branch_rollouts

    def branch(model, task, actor, start, length, gen, report=None, member="random"):
        out = real_branch(model, task, actor, start, length, gen, report=report, member=member)
        # the ensemble's mean of the members' predictions, recomputed here
        mean = model.predict_members(out["obs"].expand(model.ensemble_size, *out["obs"].shape),
                                     out["act"].expand(model.ensemble_size, *out["act"].shape)).mean(0)
        torch.testing.assert_close(out["next_obs"], mean)
        real_obs = torch.as_tensor(algo.real.all()["obs"])
        assert (real_obs == start[0]).all(dim=1).any()           # the start state is a real one
        events.append(("rollout", start.shape[0], member, out["obs"].shape[0]))
        return out

    real_update = algo.agent.update

    def update(batch):
        events.append(("update", len(algo.imagined)))
        return real_update(batch)

    monkeypatch.setattr(mbpo_loop, "branch_rollouts", branch)
    monkeypatch.setattr(algo.agent, "update", update)
    from mbrl_lib.clock import Stopwatch

    algo.iteration(0, Stopwatch())
    assert events == [e for u in range(7) for e in (("rollout", 1, "mean", k), ("update", k * (u + 1)))]
    # a chunk of updates (the faster option) branches all their rollouts before the first of them
    cfg.mbpo_rollout_chunk, cfg.sac_updates_per_iter = 5, 5
    algo, events[:] = mbpo_loop.MBPO(cfg, torch.device("cpu")), []
    real_update = algo.agent.update
    monkeypatch.setattr(algo.agent, "update", update)
    algo.iteration(0, Stopwatch())
    assert events[0] == ("rollout", 5, "mean", 5 * k) and [e[0] for e in events[1:]] == ["update"] * 5


def test_an_iteration_logs_what_may_explain_the_ranking_of_the_rollout_lengths(tmp_path):
    # the model's 1-step and k-step error on the evaluation episodes, the share of real data in
    # the SAC batches, the critics' target scale; without a model (k = 0) the errors are NaN
    import math

    from mbrl_lib.experiments import load_config, run_experiment
    from mbrl_lib.experiments.fingerprint import FAMILIES
    from mbrl_lib.experiments.run_folder import read_metrics

    for family in ("mbpo_k0", "mbpo_k10"):
        name, overrides = FAMILIES[family]
        cfg = load_config(name, overrides + ["progress=false", "num_threads=1"], seed=2)
        run_experiment(cfg, tmp_path / family, plots=False, log=False)
        rows = read_metrics(tmp_path / family / "metrics.csv")
        for r in rows:
            assert math.isfinite(r["sac_target_mean"])
            if family == "mbpo_k0":
                assert math.isnan(r["model_error_1step"]) and r["sac_real_fraction"] == 1.0
            else:
                assert 0 < r["model_error_1step"] and 0 < r["model_error_kstep"] and 0 < r["sac_real_fraction"] < 1


def test_the_model_error_on_episodes_is_the_open_loop_error_of_its_windows():
    import math

    from mbrl_lib.algorithms.episodes import model_errors_on
    from mbrl_lib.models import DynamicsModel
    from mbrl_lib.models.evaluation import open_loop_error

    model = DynamicsModel(OBS_DIM, ACT_DIM, ensemble_size=2, hidden_sizes=(8,), seed=0)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(13, OBS_DIM)).astype(np.float32)
    act = rng.uniform(-1, 1, (12, ACT_DIM)).astype(np.float32)
    model.update_normalizer(obs[:-1], act, obs[1:])
    episode = {"obs": obs[:-1], "act": act, "next_obs": obs[1:]}
    one, three = model_errors_on(model, [episode], k=3, stride=5)      # windows from t = 0, 5
    windows = np.stack([obs[0:4], obs[5:9]]), np.stack([act[0:3], act[5:8]])
    expected = open_loop_error(model, *windows, horizon=3)["mean_prediction_error"]
    assert np.isclose(one, expected[0]) and np.isclose(three, expected[2])
    assert all(math.isnan(v) for v in model_errors_on(model, [episode], k=20))   # no window fits
