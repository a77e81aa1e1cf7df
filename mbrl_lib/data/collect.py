"""Collecting whole episodes from a ``gymnasium.vector`` environment with any policy.

Running several episodes side by side matters for model-based control: the MPC policy then
plans for all of them in one batched tensor program instead of one episode at a time.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from mbrl_lib.data.buffer import FIELDS

Policy = Callable[[np.ndarray], np.ndarray]
"""A policy maps observations (n_envs, obs_dim) to actions (n_envs, act_dim).

It may also have ``reset(mask)``: called with a boolean mask (n_envs,) of the environments
whose episodes just ended, so it can forget per-episode state (an MPC warm start, say).

A policy whose call takes an ``active`` keyword is called as ``policy(obs, active=mask)``
with the (n_envs,) boolean mask of the environments whose steps are recorded. The others
are idling until the budget is met; their actions are stepped but thrown away, so a costly
policy (MPC) may skip the work for them and return any valid action.
"""


class RandomPolicy:
    """Uniform random actions in a Box action space, seeded.

    Example:
        >>> import gymnasium as gym
        >>> pi = RandomPolicy(gym.spaces.Box(-1, 1, (2,)), seed=0)
        >>> pi(np.zeros((4, 3))).shape
        (4, 2)
    """

    def __init__(self, action_space: gym.spaces.Box, seed: int | None = None) -> None:
        if not isinstance(action_space, gym.spaces.Box):
            raise TypeError(f"RandomPolicy needs a Box action space, got {type(action_space).__name__}")
        # a vector env's action space has a leading n_envs axis: keep the single-env bounds
        self.low = np.asarray(action_space.low, np.float32).reshape(-1, action_space.shape[-1])[0]
        self.high = np.asarray(action_space.high, np.float32).reshape(-1, action_space.shape[-1])[0]
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        n = np.asarray(obs).shape[0]
        return self.rng.uniform(self.low, self.high, size=(n, self.low.shape[0])).astype(np.float32)


@dataclass
class CollectResult:
    """What :func:`collect_episodes` returns.

    Attributes:
        transitions: the five buffer fields (see ``ReplayBuffer``) of every finished episode,
            concatenated episode after episode.
        episode_returns: (n_episodes,) undiscounted return of each finished episode.
        episode_lengths: (n_episodes,) number of steps of each finished episode.
        trajectories: one dict of arrays per finished episode, in the order they finished.
    """

    transitions: dict[str, np.ndarray]
    episode_returns: np.ndarray
    episode_lengths: np.ndarray
    trajectories: list[dict[str, np.ndarray]] = field(default_factory=list)

    @property
    def num_steps(self) -> int:
        return int(self.episode_lengths.sum())


def _takes_active_mask(policy: Policy) -> bool:
    try:
        params = inspect.signature(policy).parameters
    except (TypeError, ValueError):  # builtins and some C callables have no signature
        return False
    return "active" in params


def make_vector_env(env_id: str, num_envs: int, **env_kwargs) -> gym.vector.VectorEnv:
    """A synchronous vector env whose finished sub-envs reset in the same step.

    With ``SAME_STEP`` autoreset the last observation of an episode arrives in
    ``info["final_obs"]`` and the returned observation already starts the next episode.
    """
    if num_envs < 1:
        raise ValueError(f"make_vector_env: num_envs must be >= 1, got {num_envs}")
    return gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
        **env_kwargs,
    )


def _episode_limit(vec_env: gym.vector.VectorEnv) -> int | None:
    """The time limit of the sub-environments, if they have one."""
    envs = getattr(vec_env, "envs", None)
    spec = envs[0].spec if envs else vec_env.spec
    return getattr(spec, "max_episode_steps", None)


def collect_episodes(
    vec_env: gym.vector.VectorEnv,
    policy: Policy,
    num_steps: int | None = None,
    num_episodes: int | None = None,
    seed: int | None = None,
    progress: bool = False,
    desc: str = "collect",
) -> CollectResult:
    """Run whole episodes in ``vec_env`` with ``policy`` until a budget is met.

    Args:
        vec_env: made by :func:`make_vector_env` (``SAME_STEP`` autoreset).
        policy: observations (n_envs, obs_dim) -> actions (n_envs, act_dim).
        num_steps: stop once the finished episodes hold at least this many steps; episodes are
            never cut, so the total can exceed it by up to one episode per environment.
        num_episodes: or stop after exactly this many finished episodes.
        seed: seeds the first reset (sub-env i gets ``seed + i``), making the run reproducible.
        progress: show a tqdm bar over steps.

    Returns:
        A :class:`CollectResult`. Episodes still running when the budget is met are dropped.
    """
    if (num_steps is None) == (num_episodes is None):
        raise ValueError("collect_episodes: give exactly one of num_steps and num_episodes")
    budget = num_steps if num_steps is not None else num_episodes
    if budget < 1:
        raise ValueError(f"collect_episodes: the budget must be >= 1, got {budget}")
    if getattr(vec_env, "autoreset_mode", None) != gym.vector.AutoresetMode.SAME_STEP:
        raise ValueError("collect_episodes: make the vector env with make_vector_env (SAME_STEP autoreset)")

    n = vec_env.num_envs
    obs, _ = vec_env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(np.ones(n, bool))
    running = [{f: [] for f in FIELDS} for _ in range(n)]
    # Only so many episodes are needed: an env that would start a surplus episode idles.
    active = np.ones(n, bool)
    if num_episodes is not None:
        started = min(n, num_episodes)
    else:
        # with fixed-length episodes, start no more episodes than the step budget needs
        horizon = _episode_limit(vec_env)
        started = n if horizon is None else min(n, -(-num_steps // horizon))
    active[started:] = False
    finished: list[dict[str, np.ndarray]] = []
    steps_done = 0
    bar = tqdm(total=budget, desc=desc, unit="step" if num_steps else "ep", disable=not progress, leave=False)

    pass_mask = _takes_active_mask(policy)

    def budget_met() -> bool:
        if num_episodes is not None:
            return len(finished) >= num_episodes
        return steps_done >= num_steps

    while not budget_met():
        act = policy(obs, active=active.copy()) if pass_mask else policy(obs)
        act = np.asarray(act, dtype=np.float32)
        next_obs, rew, terminated, truncated, info = vec_env.step(act)
        done = terminated | truncated
        real_next = next_obs.copy()
        if done.any():
            final = info["final_obs"]
            for i in np.flatnonzero(done):
                real_next[i] = final[i]
        for i in np.flatnonzero(active):
            ep = running[i]
            ep["obs"].append(obs[i])
            ep["act"].append(act[i])
            ep["rew"].append(rew[i])
            ep["next_obs"].append(real_next[i])
            ep["terminated"].append(terminated[i])
            if done[i]:
                traj = {f: np.asarray(v, dtype=bool if f == "terminated" else np.float32) for f, v in ep.items()}
                finished.append(traj)
                steps_done += len(traj["rew"])
                bar.update(len(traj["rew"]) if num_steps else 1)
                running[i] = {f: [] for f in FIELDS}
                if num_episodes is not None:
                    # start another episode here only if the budget can still use one
                    active[i] = started < num_episodes
                    started += int(active[i])
        if num_steps is not None and done.any():
            # Every env that ended an episode this step (recording or idle) starts a recorded
            # one only if the episodes already under way will not fill the budget. An episode
            # under way is projected at its length so far, and at no less than the time limit
            # when there is one: it may end sooner, but then an idle env that finishes later
            # re-enters here, so the budget is always met, while fixed-length episodes
            # (the reacher, the cheetah) are started exactly as many times as needed.
            floor = horizon or 1
            active[done] = False
            for i in np.flatnonzero(done):
                projected = sum(max(len(running[j]["rew"]), floor) for j in np.flatnonzero(active))
                active[i] = steps_done + projected < num_steps
        if done.any() and hasattr(policy, "reset"):
            policy.reset(done)
        obs = next_obs
    bar.close()

    if num_episodes is not None:
        finished = finished[:num_episodes]
    transitions = {f: np.concatenate([t[f] for t in finished]) for f in FIELDS}
    return CollectResult(
        transitions=transitions,
        episode_returns=np.array([t["rew"].sum() for t in finished], np.float64),
        episode_lengths=np.array([len(t["rew"]) for t in finished], np.int64),
        trajectories=finished,
    )
