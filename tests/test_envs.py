"""Tests of mbrl_lib.envs: registration, gymnasium API conformity, batched task functions."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import mbrl_lib  # noqa: F401  (registers the environments)
from mbrl_lib import envs
from mbrl_lib.envs import OBSTACLES, get_task, is_free, known_env_ids
from mbrl_lib.envs.reacher7dof import ARM_JOINTS, FIXED_TARGET, PUSHER_XML, TARGET_HIGH, TARGET_LOW

OURS = {
    "mbrl_lib/Obstacles-v0": 100,
    "mbrl_lib/Reacher7DOF-v0": 200,
    "mbrl_lib/Reacher7DOFRandomTarget-v0": 200,
    "mbrl_lib/HalfCheetah-v0": 500,
    "mbrl_lib/HalfCheetah2017-v0": 1000,
}
MUJOCO_OURS = ["mbrl_lib/Reacher7DOF-v0", "mbrl_lib/Reacher7DOFRandomTarget-v0", "mbrl_lib/HalfCheetah-v0",
               "mbrl_lib/HalfCheetah2017-v0"]
V5 = ["HalfCheetah-v5", "Hopper-v5", "Swimmer-v5", "Ant-v5", "Reacher-v5", "Pusher-v5"]
# check_env warns about infinite Box bounds; the cheetah's x position and velocities are
# unbounded, so for it these two are expected (Obstacles and Reacher7DOF have finite bounds).
INFINITE_BOUND_WARNINGS = ("minimum value is -infinity", "maximum value is infinity")


_GL_PROBE = """
import gymnasium as gym, mbrl_lib
env = gym.make("mbrl_lib/Reacher7DOF-v0", render_mode="rgb_array", width=64, height=64)
env.reset(seed=0)
assert env.render().shape == (64, 64, 3)
"""


@pytest.fixture(scope="session")
def gl_available() -> bool:
    """Whether MuJoCo can render offscreen here (probed in a subprocess: a broken GL stack may
    abort the process instead of raising)."""
    try:
        result = subprocess.run(
            [sys.executable, "-c", _GL_PROBE],
            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
            capture_output=True,
            timeout=120,
        )
    except subprocess.TimeoutExpired:
        return False
    return result.returncode == 0


def collect(env_id: str, num_steps: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Random-action transitions through gym.make (with resets), stacked into arrays."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    rows: dict[str, list] = {k: [] for k in ("obs", "act", "next_obs", "rew", "term", "info")}
    for _ in range(num_steps):
        act = env.action_space.sample()
        next_obs, rew, term, trunc, info = env.step(act)
        for key, value in zip(rows, (obs, act, next_obs, rew, term, info), strict=True):
            rows[key].append(value)
        obs = next_obs
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    out = {k: np.asarray(v) for k, v in rows.items() if k != "info"}
    out["info"] = rows["info"]
    return out


def batched(task, data: dict[str, np.ndarray], dtype=torch.float64, shape=None):
    """Call the task's reward and terminated once on all transitions (optionally reshaped)."""
    tensors = [torch.as_tensor(data[k], dtype=dtype) for k in ("obs", "act", "next_obs")]
    if shape is not None:
        tensors = [t.reshape(*shape, t.shape[-1]) for t in tensors]
    return task.reward(*tensors), task.terminated(*tensors)


# ------------------------------------------------------------------------- registration


def test_registration_and_episode_lengths():
    for env_id, length in OURS.items():
        assert env_id in gym.registry
        assert gym.spec(env_id).max_episode_steps == length
        env = gym.make(env_id)
        env.reset(seed=0)
        steps, done = 0, False
        while not done:
            # the zero action never reaches the Obstacles goal, so episodes run to the limit
            _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape))
            steps += 1
            done = term or trunc
        assert steps == length and trunc and not term
        env.close()


def test_reimport_does_not_reregister():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an id is registered twice
        importlib.reload(envs)
    assert set(OURS) <= set(gym.registry)


@pytest.mark.parametrize("env_id", list(OURS))
def test_check_env(env_id, gl_available):
    env = gym.make(env_id)
    needs_gl = env_id in MUJOCO_OURS
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # check_env also renders every declared render mode (needs GL for MuJoCo)
        check_env(env.unwrapped, skip_render_check=needs_gl and not gl_available)
    messages = [str(w.message) for w in caught]
    if env_id in ("mbrl_lib/HalfCheetah-v0", "mbrl_lib/HalfCheetah2017-v0"):
        messages = [m for m in messages if not any(s in m for s in INFINITE_BOUND_WARNINGS)]
    assert messages == []
    env.close()


# --------------------------------------------------------- batched task functions (ours)


@pytest.mark.parametrize("env_id", list(OURS))
def test_batched_reward_matches_env_step(env_id):
    data = collect(env_id, 1000)
    task = get_task(env_id)
    for dtype, atol in ((torch.float64, 1e-9), (torch.float32, 1e-5)):
        reward, terminated = batched(task, data, dtype=dtype)
        assert reward.shape == (1000,) and reward.dtype == dtype
        assert terminated.shape == (1000,) and terminated.dtype == torch.bool
        tol = atol * max(1.0, float(np.abs(data["rew"]).max()))
        np.testing.assert_allclose(reward.numpy(), data["rew"], rtol=0, atol=tol)
        np.testing.assert_array_equal(terminated.numpy(), data["term"])
    # an extra leading batch dimension gives the same numbers
    reward2, terminated2 = batched(task, data, shape=(10, 100))
    assert reward2.shape == (10, 100)
    np.testing.assert_allclose(reward2.reshape(-1).numpy(), data["rew"], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(terminated2.reshape(-1).numpy(), data["term"])
    if env_id == "mbrl_lib/HalfCheetah-v0":
        # the posture penalty is exercised: some steps are penalised, some not
        penalised = data["next_obs"][:, 9] - data["rew"] > 1.0
        assert 0 < penalised.sum() < 1000
    if env_id == "mbrl_lib/Obstacles-v0":
        assert any(info["refused"] for info in data["info"])


def test_batched_bfloat16_and_broadcast():
    for env_id in known_env_ids():
        task = get_task(env_id)
        obs = torch.zeros(3, 5, task.obs_dim, dtype=torch.bfloat16)
        act = torch.zeros(3, 5, task.act_dim, dtype=torch.bfloat16)
        if env_id in ("Hopper-v5", "Ant-v5"):
            obs[..., 0] = 0.75  # healthy height
        reward = task.reward(obs, act, obs)
        assert reward.shape == (3, 5) and reward.dtype == torch.bfloat16
        assert task.terminated(obs, act, obs).shape == (3, 5)
        # leading shapes broadcast: one obs per row, 5 candidate actions
        assert task.reward(obs[:, :1], act, obs).shape == (3, 5)


@pytest.mark.gpu
def test_batched_on_cuda():
    for env_id in known_env_ids():
        task = get_task(env_id)
        obs = torch.randn(4, 7, task.obs_dim, device="cuda")
        act = torch.rand(4, 7, task.act_dim, device="cuda")
        next_obs = torch.randn(4, 7, task.obs_dim, device="cuda")
        reward = task.reward(obs, act, next_obs)
        assert reward.device.type == "cuda" and reward.shape == (4, 7)
        expected = task.reward(obs.cpu(), act.cpu(), next_obs.cpu())
        torch.testing.assert_close(reward.cpu(), expected)
        assert task.terminated(obs, act, next_obs).device.type == "cuda"


def test_task_bad_input_errors():
    task = get_task("mbrl_lib/HalfCheetah-v0")
    obs, act = torch.zeros(4, 21), torch.zeros(4, 6)
    with pytest.raises(ValueError, match=r"obs must have shape \(\*B, 21\)"):
        task.reward(torch.zeros(4, 20), act, obs)
    with pytest.raises(ValueError, match=r"act must have shape \(\*B, 6\)"):
        task.reward(obs, torch.zeros(4, 5), obs)
    with pytest.raises(ValueError, match="do not broadcast"):
        task.reward(obs, torch.zeros(3, 6), obs)


def test_unknown_id_lists_known_ids():
    with pytest.raises(ValueError) as err:
        get_task("CartPole-v1")
    for env_id in known_env_ids():
        assert env_id in str(err.value)
    assert set(known_env_ids()) == set(OURS) | set(V5)


@pytest.mark.parametrize("env_id", list(OURS) + V5)
def test_task_fields_match_env(env_id):
    task = get_task(env_id)
    env = gym.make(env_id)
    assert task.obs_dim == env.observation_space.shape[0]
    assert task.act_dim == env.action_space.shape[0]
    np.testing.assert_allclose(task.act_low, env.action_space.low)
    np.testing.assert_allclose(task.act_high, env.action_space.high)
    assert task.episode_length == env.spec.max_episode_steps
    assert task.env_id == env_id
    env.close()


# ------------------------------------------------------- batched task functions (v5)

# per task: lowest accepted correlation between the batched and the true reward (random
# actions, 1,000 steps); exact tasks must match to 1e-6 instead (gymnasium computes the
# control cost in the float32 of the sampled action, hence not 1e-9).
V5_MIN_CORRELATION = {"HalfCheetah-v5": 0.9, "Hopper-v5": 0.99, "Swimmer-v5": 0.99, "Ant-v5": 0.95}


@pytest.mark.parametrize("env_id", V5)
def test_v5_batched_reward(env_id):
    data = collect(env_id, 1000)
    task = get_task(env_id)
    reward, terminated = (t.numpy() for t in batched(task, data))
    # terminations (Hopper's and Ant's health) are exact
    np.testing.assert_array_equal(terminated, data["term"])
    if task.reward_is_exact:
        np.testing.assert_allclose(reward, data["rew"], rtol=0, atol=1e-6)
        return
    # everything but the forward term is exact ...
    forward_true = np.array([info["reward_forward"] for info in data["info"]])
    forward_est = get_task(env_id).reward(
        *(torch.as_tensor(data[k]) for k in ("obs", "act", "next_obs"))
    ).numpy() - (data["rew"] - forward_true)
    velocity_index = {"HalfCheetah-v5": 8, "Hopper-v5": 5, "Swimmer-v5": 3, "Ant-v5": 13}[env_id]
    mean_velocity = 0.5 * (data["obs"][:, velocity_index] + data["next_obs"][:, velocity_index])
    np.testing.assert_allclose(forward_est, mean_velocity, rtol=0, atol=1e-6)
    # ... and the forward velocity estimate tracks the finite difference
    assert np.corrcoef(reward, data["rew"])[0, 1] > V5_MIN_CORRELATION[env_id]
    if env_id == "Hopper-v5":
        assert data["term"].any()  # the health termination is exercised


# ------------------------------------------------------------------------ env behaviour


@pytest.mark.parametrize("env_id", list(OURS))
def test_seed_reproducibility(env_id):
    rng = np.random.default_rng(1)
    env = gym.make(env_id)
    actions = rng.uniform(-1, 1, size=(30, env.action_space.shape[0]))

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        return np.stack([obs] + [env.step(a)[0] for a in actions])

    first, second, other = rollout(3), rollout(3), rollout(4)
    np.testing.assert_array_equal(first, second)
    if env_id == "mbrl_lib/Reacher7DOF-v0":   # the assignment's reset has no randomness left
        np.testing.assert_array_equal(first, other)
    else:
        assert not np.array_equal(first[0], other[0])
    env.close()


@pytest.mark.parametrize("env_id", list(OURS))
def test_bad_actions(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    n = env.action_space.shape[0]
    with pytest.raises(ValueError, match=rf"shape \({n + 1},\), expected shape \({n},\)"):
        env.step(np.zeros(n + 1))
    with pytest.raises(ValueError, match=rf"shape \(1, {n}\), expected shape \({n},\)"):
        env.step(np.zeros((1, n)))
    bad = np.zeros(n)
    bad[0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
    with pytest.raises(TypeError, match="numeric"):
        env.step(["left"] * n)
    # out-of-bound actions are clipped to the bounds
    env.reset(seed=5)
    clipped = env.step(5.0 * np.ones(n))[0]
    env.reset(seed=5)
    at_bound = env.step(np.ones(n))[0]
    np.testing.assert_array_equal(clipped, at_bound)
    env.close()


def test_obstacle_refusal():
    env = gym.make("mbrl_lib/Obstacles-v0").unwrapped
    # obstacle 4, (-0.1, 0.2, 0.15, 0.4), covers x in (-0.1, 0.05), y in (-0.2, 0.2)
    obs, _ = env.reset(seed=0, options={"position": (-0.15, 0.0)})
    blocked, reward, _, _, info = env.step(np.array([1.0, 0.0]))  # would end at (-0.05, 0)
    assert info["refused"]
    np.testing.assert_array_equal(blocked, obs)
    assert reward == pytest.approx(-np.hypot(-0.15 - 0.7, 0.8), abs=1e-6)
    moved, _, _, _, info = env.step(np.array([0.0, 1.0]))  # (-0.15, 0.1) is free
    assert not info["refused"]
    np.testing.assert_allclose(moved[:2], [-0.15, 0.1], atol=1e-6)
    # leaving the square is refused too
    obs, _ = env.reset(options={"position": (0.95, 0.95)})
    assert env.step(np.array([1.0, 0.0]))[4]["refused"]
    # every obstacle's centre is blocked, the corners of the square are free inside
    for tlx, tly, w, h in OBSTACLES:
        assert not is_free(np.array([tlx + w / 2, tly - h / 2]))
    assert is_free(np.array([[0.98, 0.98], [-0.98, -0.98]])).all()
    assert not is_free(np.array([0.99, 0.0]))
    with pytest.raises(ValueError, match="position"):
        env.reset(options={"position": (-0.02, 0.0)})  # inside obstacle 4


def test_obstacles_goal_termination():
    env = gym.make("mbrl_lib/Obstacles-v0")
    obs, _ = env.reset(seed=0, options={"position": (0.7, -0.65)})
    next_obs, reward, terminated, truncated, info = env.step(np.array([0.0, -1.0]))
    np.testing.assert_allclose(next_obs, [0.7, -0.75, 0.7, -0.8], atol=1e-6)
    assert terminated and not truncated
    assert reward == pytest.approx(-0.05, abs=1e-6)
    task = get_task("mbrl_lib/Obstacles-v0")
    args = [torch.as_tensor(x)[None] for x in (obs, np.array([0.0, -1.0]), next_obs)]
    assert task.terminated(*args).item()
    assert task.reward(*args).item() == pytest.approx(reward, abs=1e-6)
    # from further away the same move does not terminate
    env.reset(options={"position": (0.7, -0.5)})
    assert not env.step(np.array([0.0, -1.0]))[2]


def test_obstacles_batched_termination_near_goal():
    # random actions rarely reach the goal, so test the batched termination on one-step
    # transitions from random points around it
    env = gym.make("mbrl_lib/Obstacles-v0")
    rng = np.random.default_rng(0)
    rows = []
    for start in rng.uniform([0.5, -0.98], [0.9, -0.6], size=(300, 2)):
        if not is_free(start):
            continue
        obs, _ = env.reset(options={"position": start})
        act = rng.uniform(-1, 1, size=2)
        next_obs, rew, term, _, _ = env.step(act)
        rows.append((obs, act, next_obs, rew, term))
    obs, act, next_obs, rew, term = (np.array(x) for x in zip(*rows, strict=True))
    assert 10 < term.sum() < len(term)
    task = get_task("mbrl_lib/Obstacles-v0")
    args = [torch.as_tensor(x, dtype=torch.float32) for x in (obs, act, next_obs)]
    np.testing.assert_array_equal(task.terminated(*args).numpy(), term)
    np.testing.assert_allclose(task.reward(*args).numpy(), rew, rtol=0, atol=1e-6)


def test_obstacles_start_region():
    # the assignment's: uniform in x in [-0.99, 0.59], y in [0.26, 0.99], redrawn until free
    env = gym.make("mbrl_lib/Obstacles-v0")
    starts = np.array([env.reset(seed=s)[0] for s in range(2000)])
    assert starts.dtype == np.float32
    xy = starts[:, :2]
    assert (xy[:, 0] >= -0.99).all() and (xy[:, 0] <= 0.59).all()
    assert (xy[:, 1] >= 0.26).all() and (xy[:, 1] <= 0.99).all()
    assert is_free(xy).all()                      # never inside an obstacle or on the border
    # the whole box is used: close to each of its sides
    assert xy[:, 0].min() < -0.95 and xy[:, 0].max() > 0.55
    assert xy[:, 1].min() < 0.30 and xy[:, 1].max() > 0.95
    # about the share of the box that obstacle 1 (x in (-0.4, 0), y in (0.5, 0.8)) covers is
    # redrawn, so no start lies in it although it is inside the box
    box = (0.59 + 0.99) * (0.99 - 0.26)
    assert not ((xy[:, 0] > -0.4) & (xy[:, 0] < 0.0) & (xy[:, 1] > 0.5) & (xy[:, 1] < 0.8)).any()
    assert 0.4 * 0.3 / box > 0.1
    np.testing.assert_allclose(starts[:, 2:], np.tile([0.7, -0.8], (2000, 1)), atol=1e-7)


def test_obstacles_rules_of_the_assignment():
    from mbrl_lib.envs import obstacles

    assert obstacles.OBSTACLES == ((-0.4, 0.8, 0.4, 0.3), (-0.9, 0.3, 0.2, 0.6), (0.6, -0.1, 0.12, 0.4),
                                   (-0.1, 0.2, 0.15, 0.4), (0.1, -0.7, 0.3, 0.15))
    assert obstacles.GOAL == (0.7, -0.8) and obstacles.GOAL_RADIUS == 0.1 and obstacles.STEP_SCALE == 0.1
    env = gym.make("mbrl_lib/Obstacles-v0")
    env.reset(seed=0, options={"position": (0.2, 0.5)})
    obs = env.step(np.array([5.0, -5.0]))[0]            # clipped to (1, -1), then scaled by 0.1
    np.testing.assert_allclose(obs[:2], [0.3, 0.4], atol=1e-6)
    # leaving the square is no way out in imagination: only the goal terminates a planned
    # episode (our planners stop counting rewards at termination; the assignment's ignore it)
    task = get_task("mbrl_lib/Obstacles-v0")
    nxt = torch.tensor([[1.0, 0.0, 0.7, -0.8], [0.0, -0.995, 0.7, -0.8], [0.72, -0.75, 0.7, -0.8]])
    assert task.terminated(torch.zeros(3, 4), torch.zeros(3, 2), nxt).tolist() == [False, False, True]


def test_draw_obstacles():
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    assert envs.draw_obstacles(ax) is ax
    assert len(ax.patches) >= len(OBSTACLES) + 1


def test_reacher_physics_is_the_assignments():
    env = gym.make("mbrl_lib/Reacher7DOF-v0").unwrapped
    m = env.model
    assert env.frame_skip == 2 and env.dt == pytest.approx(0.02)
    assert gym.spec("mbrl_lib/Reacher7DOF-v0").max_episode_steps == 200
    assert m.opt.gravity.tolist() == [0.0, 0.0, 0.0] and m.opt.timestep == pytest.approx(0.01)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER and m.opt.iterations == 100
    names = [m.joint(i).name for i in range(m.njnt)]
    assert names == list(ARM_JOINTS) and (m.nq, m.nv, m.nu) == (7, 7, 7)
    np.testing.assert_allclose(m.dof_armature, 0.004)
    np.testing.assert_allclose(m.dof_damping, [2.0, 2.0, 0.8, 0.8, 0.8, 0.8, 0.8])
    np.testing.assert_allclose(m.actuator_gear[:, 0], [20, 10, 10, 10, 10, 10, 10])
    np.testing.assert_allclose(m.actuator_ctrlrange, np.tile([-1.0, 1.0], (7, 1)))
    assert m.actuator_ctrllimited.all()
    colliding = {m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]}
    assert colliding == {"table", "fingertip"}
    assert m.geom("table").pos[2] == pytest.approx(-0.425)
    tip = m.geom("fingertip")
    assert m.body(tip.bodyid[0]).name == "r_wrist_roll_link" and tip.size[0] == pytest.approx(0.08)
    np.testing.assert_allclose(tip.pos, [0.03, 0, 0])
    finger = m.site("finger")
    assert m.body(finger.bodyid[0]).name == "r_wrist_roll_link"
    np.testing.assert_allclose(finger.pos, 0.0)
    assert m.body(m.site("target").bodyid[0]).name == "world"
    # the arm's chain is gymnasium's pusher.xml: same link offsets, axes and ranges
    pusher = mujoco.MjModel.from_xml_path(PUSHER_XML)
    for name in ARM_JOINTS:
        np.testing.assert_allclose(m.joint(name).range, pusher.joint(name).range)
        np.testing.assert_allclose(m.joint(name).axis, pusher.joint(name).axis)
        body = m.body(m.joint(name).bodyid[0]).name
        np.testing.assert_allclose(m.body(body).pos, pusher.body(body).pos)


def test_reacher_reset_observation_and_reward():
    env = gym.make("mbrl_lib/Reacher7DOF-v0").unwrapped
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs[:14], 0.0)             # the model's initial pose, at rest
        np.testing.assert_array_equal(obs[17:20], FIXED_TARGET)  # the assignment's target
        np.testing.assert_array_equal(env.data.qpos, 0.0)
    first = env.reset(seed=0)[0]
    np.testing.assert_array_equal(env.reset(seed=123)[0], first)  # every episode starts the same
    # observation layout after a step: qpos, qvel / 10, fingertip (current), target
    obs, reward, terminated, _, info = env.step(np.ones(7))
    np.testing.assert_array_equal(obs[:7], env.data.qpos)
    np.testing.assert_allclose(obs[7:14], env.data.qvel / 10)
    site = env.data.site("finger").xpos.copy()
    mujoco.mj_kinematics(env.model, env.data)
    np.testing.assert_array_equal(obs[14:17], site)             # up to date with qpos
    assert reward == pytest.approx(-10 * np.linalg.norm(obs[14:17] - obs[17:20]))
    assert info["distance"] == pytest.approx(np.linalg.norm(obs[14:17] - obs[17:20]))
    assert not terminated
    for _ in range(10):
        moved = env.step(np.ones(7))[0]
    assert np.linalg.norm(moved[14:17] - first[14:17]) > 0.1   # a full action moves the arm


def test_reacher_random_target_option():
    env = gym.make("mbrl_lib/Reacher7DOFRandomTarget-v0").unwrapped
    assert env.target_mode == "random"
    targets = []
    for seed in range(300):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs[:14], 0.0)
        targets.append(obs[17:20])
        np.testing.assert_array_equal(obs[17:20], env.model.site("target").pos)
    targets = np.array(targets)
    low, high = np.array(TARGET_LOW), np.array(TARGET_HIGH)
    assert (targets >= low).all() and (targets <= high).all()
    assert (targets.min(0) < low + 0.1 * (high - low)).all()   # uniform over the whole box
    assert (targets.max(0) > high - 0.1 * (high - low)).all()
    with pytest.raises(ValueError, match="target must be 'fixed'"):
        gym.make("mbrl_lib/Reacher7DOF-v0", target="box")


def test_half_cheetah_observation_and_reset_noise():
    env = gym.make("mbrl_lib/HalfCheetah-v0").unwrapped
    assert env.frame_skip == 1 and env.dt == pytest.approx(0.01)
    qpos, qvel = [], []
    for seed in range(200):
        obs, _ = env.reset(seed=seed)
        qpos.append(obs[:9] - env.init_qpos)
        qvel.append(obs[9:18] - env.init_qvel)
    qpos, qvel = np.array(qpos), np.array(qvel)
    assert np.abs(qpos).max() <= 0.1  # uniform in [-0.1, 0.1]
    assert 0.08 < qvel.std() < 0.12  # normal, sd 0.1
    obs = env.step(np.zeros(6))[0]
    np.testing.assert_array_equal(obs[:9], env.data.qpos)
    np.testing.assert_array_equal(obs[9:18], env.data.qvel)
    np.testing.assert_array_equal(obs[18:21], env.data.body("torso").xipos)


@pytest.mark.parametrize("env_id", list(OURS))
def test_render_rgb_array(env_id, gl_available):
    if env_id in MUJOCO_OURS and not gl_available:
        pytest.skip("no offscreen OpenGL (MuJoCo rendering needs MUJOCO_GL=egl or osmesa)")
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # not a blank image
    if env_id in ("mbrl_lib/HalfCheetah-v0", "mbrl_lib/HalfCheetah2017-v0"):
        assert env.unwrapped.camera_name == "track"  # the camera that follows the robot
    env.close()


@pytest.mark.slow  # EGL rendering, several seconds: make test runs it, make test-fast does not
def test_rendering_then_training_does_not_crash(gl_available):
    """Rendering with Mesa's EGL, then building a torch optimizer (which imports triton) must not
    segfault: run in a fresh interpreter so a crash fails this test instead of the session."""
    if not gl_available:
        pytest.skip("no offscreen OpenGL")
    import subprocess
    import sys

    code = (
        "import gymnasium as gym, mbrl_lib, torch\n"
        "env = gym.make('mbrl_lib/HalfCheetah-v0', render_mode='rgb_array', width=32, height=32)\n"
        "env.reset(seed=0); env.render(); env.close()\n"
        "torch.optim.Adam([torch.zeros(1, requires_grad=True)])\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]


def test_obstacle_true_dynamics_equal_env_step_on_random_transitions():
    # The batched true dynamics that chapters 5 and 8 plan with are env.step, bit for bit,
    # including refused moves (into obstacles and out of the square) and out-of-range actions.
    from mbrl_lib.envs.obstacle_dynamics import ObstacleDynamics

    env = gym.make("mbrl_lib/Obstacles-v0")
    rng = np.random.default_rng(0)
    obs_list, act_list, next_list, refused = [], [], [], 0
    obs, _ = env.reset(seed=0)
    for _ in range(3000):
        act = rng.uniform(-1.5, 1.5, size=2).astype(np.float32)  # some beyond the clip range
        nxt, _, terminated, truncated, info = env.step(act)
        obs_list.append(obs)
        act_list.append(act)
        next_list.append(nxt)
        refused += bool(info["refused"])
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
    env.close()
    assert refused > 50  # the check covers refused moves
    o, a, n = (torch.as_tensor(np.stack(x)) for x in (obs_list, act_list, next_list))
    pred = ObstacleDynamics().predict_members(o[None], a[None])[0]
    assert pred.dtype == torch.float32
    assert torch.equal(pred, n)


#: link masses (kg) of the assignment's arm, every geom at MuJoCo's default density 1000
ASSIGNMENT_LINK_MASSES = {
    "r_shoulder_pan_link": 24.31, "r_shoulder_lift_link": 10.47, "r_upper_arm_roll_link": 0.285,
    "r_upper_arm_link": 5.43, "r_elbow_flex_link": 1.357, "r_forearm_roll_link": 0.285,
    "r_forearm_link": 2.809, "r_wrist_flex_link": 0.0168, "r_wrist_roll_link": 2.145,
}


def _pusher_chain_at_density_1000() -> mujoco.MjModel:
    """The same chain compiled a second way: pusher.xml's text with its default density
    replaced, the gripper and object bodies cut, and the fingertip sphere written into the XML;
    its masses and inertias come from MuJoCo's XML compiler, not from our MjSpec edits."""
    import xml.etree.ElementTree as ET

    root = ET.parse(PUSHER_XML).getroot()
    root.find("default/geom").set("density", "1000")
    world = root.find("worldbody")
    for body in list(world.findall("body")):
        if body.get("name") in ("object", "goal"):
            world.remove(body)
    wrist = root.find(".//body[@name='r_wrist_roll_link']")
    for child in list(wrist):
        if child.tag in ("geom", "body"):
            wrist.remove(child)
    ET.SubElement(wrist, "geom", type="sphere", size="0.08", pos="0.03 0 0")
    for actuators in root.findall("actuator"):
        for motor in list(actuators):
            if motor.get("joint") not in ARM_JOINTS:
                actuators.remove(motor)
    return mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))


def test_reacher_masses_and_inertias_are_the_assignments():
    m = gym.make("mbrl_lib/Reacher7DOF-v0").unwrapped.model
    reference = _pusher_chain_at_density_1000()
    for name, mass in ASSIGNMENT_LINK_MASSES.items():
        assert m.body(name).mass[0] == pytest.approx(mass, rel=0.01), name
        np.testing.assert_allclose(m.body(name).inertia, reference.body(name).inertia, rtol=0.01, err_msg=name)
        np.testing.assert_allclose(m.body(name).ipos, reference.body(name).ipos, atol=1e-9, err_msg=name)
    # revision 2's arm (pusher.xml's density 300) would be 0.3x: the check can tell them apart
    assert m.body("r_shoulder_pan_link").mass[0] > 3 * 7.29


def test_reacher_contact_solver_and_actuator_fields():
    m = gym.make("mbrl_lib/Reacher7DOF-v0").unwrapped.model
    for name in ("table", "fingertip"):
        g = m.geom(name)
        np.testing.assert_allclose(g.friction, [0.8, 0.1, 0.1])
        assert g.margin[0] == pytest.approx(0.002) and g.condim[0] == 1
        np.testing.assert_allclose(g.solref, [0.02, 1.0])
        np.testing.assert_allclose(g.solimp, [0.9, 0.95, 0.001, 0.5, 2.0])
    np.testing.assert_array_equal(m.dof_frictionloss, 0.0)
    assert (m.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE).all()
    assert (m.actuator_dyntype == mujoco.mjtDyn.mjDYN_NONE).all()
    assert (m.actuator_gaintype == mujoco.mjtGain.mjGAIN_FIXED).all()
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and m.opt.impratio == 1.0
    assert m.opt.tolerance == pytest.approx(1e-8) and m.opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert envs.task_revision("mbrl_lib/Reacher7DOF-v0") == 3
