"""Make the book's animations from the library's own code (``make media``).

Every frame below comes from running ``mbrl_lib``: a dynamics model is trained on random
data, a random-shooting MPC policy acts with it, and what it does (and, for the obstacle
field, what it imagines) is drawn. Nothing is drawn by hand.

Outputs (next to this file):

* ``mpc_obstacles.gif``: two episodes of MPC in the obstacle field (model trained on 5,000
  random steps). At every step, 40 of the K candidate action sequences, rolled out through
  the learned model (each member rolls its own trajectory, the drawing shows their mean),
  coloured by the rank of their imagined return; the chosen plan highlighted; the path so far.
* ``cheetah_mpc.gif``: 300 steps (3 s, shown in real time) of the half-cheetah under
  learned-model MPC, rendered headless by MuJoCo (``MUJOCO_GL=egl``) with the model's
  tracking camera; the model saw 20,000 random steps only.
* ``reacher_mpc.gif``: one 200-step episode (4 s, shown in real time) of the second
  assignment's 7-joint arm (task revision 3: the assignment's masses) reaching the fixed target
  under learned-model MPC with the config's settings; the model saw 5,000 random steps only.

Usage::

    MUJOCO_GL=egl .venv/bin/python book/media/make_media.py [--seed 0] [--only obstacles|cheetah|reacher]

Everything is seeded by ``--seed``; torch uses ``--threads`` threads (default 2, the book's
machine has 2 cores). About 3-5 minutes on 2 cores.
``book/media/cem_iterations.gif`` is made by notebook 05, not here.

Next to the GIFs, ``media_facts.json`` records what each animation shows (settings, returns,
speeds, the commit that made it), so that the chapters' captions glue these numbers instead of
typing them. A run with ``--only`` updates its own entry and keeps the other.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

# MuJoCo picks its OpenGL backend when it is first imported: headless needs EGL (or OSMesa).
os.environ.setdefault("MUJOCO_GL", "egl")
# OpenMP threads that spin while they wait make torch 5-10x slower when other processes share
# the cores (measured here: 2 threads, 100 training steps 36 s spinning vs 2.8 s passive).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium as gym  # noqa: E402
import imageio.v3 as iio  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import Tensor  # noqa: E402

import mbrl_lib  # noqa: E402,F401  (registers the mbrl_lib/... environment ids)
from mbrl_lib.algorithms.model_fit import build_model, fit_dynamics  # noqa: E402
from mbrl_lib.algorithms.mpc import build_mpc_policy  # noqa: E402
from mbrl_lib.algorithms.seeding import stream_seed  # noqa: E402
from mbrl_lib.configs import ExperimentConfig  # noqa: E402
from mbrl_lib.data import RandomPolicy, ReplayBuffer, collect_episodes, make_vector_env  # noqa: E402
from mbrl_lib.envs import get_task  # noqa: E402
from mbrl_lib.experiments import load_config  # noqa: E402
from mbrl_lib.models import DynamicsModel  # noqa: E402
from mbrl_lib.planning import MPCPolicy  # noqa: E402

MEDIA_DIR = Path(__file__).resolve().parent
MAX_GIF_BYTES = 2 * 1024 * 1024


class RecordingObjective:
    """Wraps a planner objective and keeps the last call's candidates and their scores.

    The planner calls ``objective(start_obs (P, obs_dim), actions (P, K, H, act_dim)) -> (P, K)``;
    this passes the call through unchanged and stores its inputs and output, so the animation
    can show exactly the candidates the planner scored.
    """

    def __init__(self, inner) -> None:  # noqa: ANN001 - any objective callable
        self.inner = inner
        self.start_obs: Tensor | None = None
        self.actions: Tensor | None = None
        self.returns: Tensor | None = None

    def __call__(self, start_obs: Tensor, actions: Tensor) -> Tensor:
        returns = self.inner(start_obs, actions)
        self.start_obs, self.actions, self.returns = start_obs.clone(), actions.clone(), returns.clone()
        return returns


def record_planner_calls(policy: MPCPolicy) -> RecordingObjective:
    """Route the policy's planner calls through a :class:`RecordingObjective`."""
    recorder = RecordingObjective(policy.objective)
    policy.objective = recorder  # MPCPolicy.plan passes self.objective to planner.plan
    return recorder


def imagined_paths(model: DynamicsModel, start_obs: Tensor, actions: Tensor) -> np.ndarray:
    """Roll candidate sequences through every ensemble member; mean over members.

    Args:
        start_obs: (obs_dim,) the state planning starts from.
        actions: (N, H, act_dim) candidate sequences.

    Returns:
        (N, H + 1, obs_dim) numpy: the start state, then the members' mean imagined states,
        the same rollouts :func:`mbrl_lib.planning.imagine_returns` scores ("expectation").
    """
    e = model.ensemble_size
    n, h, a = actions.shape
    state = start_obs.reshape(1, 1, -1).expand(e, n, model.obs_dim).to(torch.float32)
    states = [state]
    with torch.inference_mode():
        for t in range(h):
            act_t = actions[:, t].reshape(1, n, a).expand(e, n, a)
            state = model.predict_members(state, act_t)
            states.append(state)
    traj = torch.stack(states, dim=2)  # (E, N, H + 1, obs_dim)
    return traj.mean(dim=0).cpu().numpy()


def collect_random(cfg: ExperimentConfig, num_steps: int, buffer: ReplayBuffer) -> None:
    env = make_vector_env(cfg.env_id, num_envs=cfg.num_envs)
    try:
        res = collect_episodes(
            env,
            RandomPolicy(env.single_action_space, seed=stream_seed(cfg.seed, 0, "collect")),
            num_steps=num_steps,
            seed=stream_seed(cfg.seed, 0, "collect"),
        )
    finally:
        env.close()
    buffer.add_trajectory(res.transitions)


def model_of_random_data(cfg: ExperimentConfig, num_steps: int):
    """(task, model, final loss): the config's model fitted on ``num_steps`` random steps
    (Algorithm 1's iteration 0)."""
    task = get_task(cfg.env_id)
    buffer = ReplayBuffer(task.obs_dim, task.act_dim, num_steps + 1000)
    collect_random(cfg, num_steps, buffer)
    model = build_model(cfg, task.obs_dim, task.act_dim, torch.device("cpu"))
    return task, model, fit_dynamics(cfg, model, buffer, 0, [])


def save_gif(path: Path, frames: list[np.ndarray], fps: float, colors: int | None = None) -> int:
    """Write an endlessly looping GIF; returns its size in bytes (fails above 2 MB).

    Args:
        frames: (height, width, 3) uint8 RGB frames.
        colors: if given, map every frame to ONE palette of this many colours (median cut on
            a sample of the frames, no dithering): rendered 3-D scenes otherwise get a
            dithered palette per frame, which flickers and compresses badly.
    """
    from PIL import Image

    video = np.stack(frames)
    if colors is not None:
        sample = Image.fromarray(np.concatenate(list(video[:: max(1, len(video) // 10)]), axis=0))
        palette = sample.quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
        video = np.stack([
            np.asarray(Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE).convert("RGB"))
            for f in video
        ])
    iio.imwrite(path, video, extension=".gif", duration=round(1000.0 / fps), loop=0)
    size = path.stat().st_size
    if size > MAX_GIF_BYTES:
        raise RuntimeError(f"{path.name} is {size / 1e6:.2f} MB, over the 2 MB limit of the book")
    return size


# ---------------------------------------------------------------------------- obstacles
def make_obstacles_gif(seed: int, out: Path, num_sequences: int = 500, num_drawn: int = 40,
                       train_steps: int = 60, num_episodes: int = 2) -> dict:
    """Train on 5,000 random steps (obstacles_1_iter), then film ``num_episodes`` MPC episodes."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from mbrl_lib.envs.obstacles import draw_obstacles

    cfg = load_config(
        "obstacles_1_iter",
        overrides=[f"num_agent_train_steps_per_iter={train_steps}",
                   f"mpc_num_action_sequences={num_sequences}"],
        seed=seed,
    )
    task, model, loss = model_of_random_data(cfg, cfg.initial_batch_size)

    policy = build_mpc_policy(cfg, model, task, stream_seed(cfg.seed, 0, "eval"))
    recorder = record_planner_calls(policy)
    pick = np.random.default_rng(seed).choice(cfg.mpc_num_action_sequences, num_drawn, replace=False)

    env = gym.make(cfg.env_id)
    episodes: list[dict] = []
    for ep in range(num_episodes):
        policy.reset()
        obs, _ = env.reset(seed=stream_seed(cfg.seed, ep, "eval"))
        path = [obs[:2].copy()]
        steps: list[dict] = []
        ret, terminated, truncated, dist = 0.0, False, False, float("nan")
        while not (terminated or truncated):
            act = policy(obs[None])[0]
            cand = recorder.actions[0]  # (K, H, 2): the candidates the planner just scored
            scores = recorder.returns[0]  # (K,) their imagined returns
            best = int(torch.argmax(scores))  # the chosen plan: random shooting takes the argmax
            idx = torch.as_tensor(np.append(pick, best))
            paths = imagined_paths(model, recorder.start_obs[0], cand[idx])[..., :2]
            # A frame shows the state s_t the plan starts from, before its first action runs.
            steps.append({"cand": paths[:-1], "cand_ret": scores[idx[:-1]].numpy(), "best": paths[-1],
                          "best_ret": float(scores[best]), "path": np.array(path), "t": len(path) - 1,
                          "dist": float(np.linalg.norm(obs[:2] - obs[2:]))})
            obs, rew, terminated, truncated, info = env.step(act)
            ret += float(rew)
            path.append(obs[:2].copy())
            dist = float(info["distance"])
        steps.append({"path": np.array(path), "t": len(path) - 1, "dist": dist, "done": True,
                      "reached": bool(terminated)})
        episodes.append({"steps": steps, "return": ret, "length": len(path) - 1, "final_distance": dist,
                         "reached_goal": bool(terminated)})
    env.close()

    cmap = colormaps["viridis"]
    dpi = 100
    fig = Figure(figsize=(4.0, 4.6), dpi=dpi)
    FigureCanvasAgg(fig)
    frames: list[np.ndarray] = []
    handles = [
        Line2D([], [], color=cmap(0.85), lw=1, label="imagined candidates (yellow: higher return)"),
        Line2D([], [], color="tab:red", lw=2.2, label="chosen plan (imagined)"),
        Line2D([], [], color="k", lw=1.6, label="path so far"),
    ]
    for ep, episode in enumerate(episodes):
        for s in episode["steps"]:
            fig.clear()
            ax = fig.add_axes((0.02, 0.12, 0.96, 0.8))
            draw_obstacles(ax, show_start=False)
            ax.set_xticks([])
            ax.set_yticks([])
            if not s.get("done"):
                # Colour by rank within this step: purple = worst, yellow = best imagined return.
                ranks = np.argsort(np.argsort(s["cand_ret"])) / max(1, len(s["cand_ret"]) - 1)
                ax.add_collection(LineCollection(list(s["cand"]), colors=cmap(ranks), lw=0.8, alpha=0.75))
                ax.plot(s["best"][:, 0], s["best"][:, 1], "-", color="tab:red", lw=2.2)
            ax.plot(s["path"][:, 0], s["path"][:, 1], "-", color="k", lw=1.6)
            ax.plot(*s["path"][-1], "o", color="k", ms=5)
            fig.legend(handles=handles, loc="lower center", fontsize=7, ncol=2, frameon=False,
                       bbox_to_anchor=(0.5, 0.0))
            fig.text(0.5, 0.975, f"random-shooting MPC, K={cfg.mpc_num_action_sequences}, "
                     f"H={cfg.mpc_horizon}, {num_drawn} candidates drawn", ha="center", va="top", fontsize=8)
            status = ("goal reached" if s["reached"] else "time is up") if s.get("done") else \
                f"best imagined return {s['best_ret']:6.1f}"
            fig.text(0.5, 0.94, f"episode {ep + 1}  step {s['t']:3d}  distance {s['dist']:.2f}  {status}",
                     ha="center", va="top", fontsize=7.5, family="monospace")
            fig.canvas.draw()
            frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        frames += [frames[-1]] * 10  # hold the episode's end for a second
    gif = out / "mpc_obstacles.gif"
    size = save_gif(gif, frames, fps=10)
    return {"file": gif, "bytes": size, "frames": len(frames), "model_loss": loss,
            "num_sequences": cfg.mpc_num_action_sequences, "num_drawn": num_drawn,
            "horizon": cfg.mpc_horizon, "ensemble_size": cfg.ensemble_size,
            "random_steps": cfg.initial_batch_size, "train_steps": train_steps,
            "episodes": [{k: v for k, v in e.items() if k != "steps"} for e in episodes]}


# ---------------------------------------------------------------------------- cheetah
OVERLAY_FONT_PX = 16
"""Height of the animations' overlay text as drawn: a 480 px wide animation shrunk to a phone's
358 px column still shows it at 12 px (the book's figures keep 11 px or more on screen)."""


def overlay_text(frame: np.ndarray, text: str, size: int = OVERLAY_FONT_PX) -> np.ndarray:
    """Write ``text`` on a white band across the top of an RGB frame, in DejaVu Sans (the font
    matplotlib ships) of ``size`` pixels."""
    from matplotlib import font_manager
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    band = size + 8
    draw.rectangle((0, 0, img.width, band), fill=(255, 255, 255))
    draw.text((6, 3), text, fill=(0, 0, 0), font=font)
    return np.asarray(img)


def make_cheetah_gif(seed: int, out: Path, num_steps: int = 300, every: int = 3,
                     random_steps: int = 20_000, train_steps: int = 8000) -> dict:
    """Train on random cheetah data, then film one MPC episode (real time, tracking camera).

    The model sees random data only (Algorithm 1's iteration 0), trained longer than the
    config's 1,500 steps: with seed 0, 8,000 steps take the cheetah to about 1 m/s within
    the 300 steps, while one or two short rounds of on-policy aggregation (1,000 MPC steps
    each) after 1,500 steps did not make it faster.
    """
    cfg = load_config(
        "halfcheetah_multi_iter",
        overrides=[f"num_agent_train_steps_per_iter={train_steps}", "mpc_num_action_sequences=1000",
                   "mpc_horizon=15", "ensemble_size=3"],
        seed=seed,
    )
    task, model, loss = model_of_random_data(cfg, random_steps)

    policy = build_mpc_policy(cfg, model, task, stream_seed(cfg.seed, 0, "eval"))
    # 480 px wide: the overlay's 16 px text stays readable when a phone shows it at 358 px
    env = gym.make(cfg.env_id, render_mode="rgb_array", width=480, height=360)
    obs, _ = env.reset(seed=stream_seed(cfg.seed, 0, "eval"))
    dt = float(env.unwrapped.dt)  # seconds of physics per action (0.01)
    frames: list[np.ndarray] = []
    ret, vels = 0.0, []
    for t in range(1, num_steps + 1):
        obs, rew, _, _, info = env.step(policy(obs[None])[0])
        ret += float(rew)
        vels.append(info["x_velocity"])
        if t % every == 0:
            # the upper quarter of the tracking camera's view is empty sky: crop it
            frame = env.render()[90:]
            frames.append(overlay_text(frame, f"MPC step {t:3d}   {t * dt:4.2f} s   "
                                                     f"v = {info['x_velocity']:+5.2f} m/s   "
                                                     f"x = {info['x_position']:+5.2f} m"))
    x_final = float(env.unwrapped.data.qpos[0])
    env.close()
    gif = out / "cheetah_mpc.gif"
    # every 3rd step of 0.01 s shown for 30 ms: real time
    size = save_gif(gif, frames, fps=1.0 / (every * dt), colors=128)
    return {"file": gif, "bytes": size, "frames": len(frames), "return": ret, "steps": num_steps,
            "seconds_shown": num_steps * dt,
            "mean_velocity": float(np.mean(vels)), "final_velocity": float(np.mean(vels[-50:])),
            "x_final": x_final, "model_loss": loss, "num_sequences": cfg.mpc_num_action_sequences,
            "horizon": cfg.mpc_horizon, "ensemble_size": cfg.ensemble_size,
            "random_steps": random_steps, "train_steps": train_steps}


def make_reacher_gif(seed: int, out: Path, every: int = 2) -> dict:
    """Train on random reacher data (the config's 5,000 steps and 1,000 training steps, as its
    iteration 0), then film one MPC episode of 200 steps with the config's planner."""
    from mbrl_lib.envs import task_revision

    cfg = load_config("reacher_multi_iter", seed=seed)
    task, model, loss = model_of_random_data(cfg, cfg.initial_batch_size)
    policy = build_mpc_policy(cfg, model, task, stream_seed(cfg.seed, 0, "eval"))
    env = gym.make(cfg.env_id, render_mode="rgb_array", width=400, height=400)
    obs, _ = env.reset(seed=stream_seed(cfg.seed, 0, "eval"))
    dt = float(env.unwrapped.dt)  # seconds per action (0.02: two physics steps)
    frames: list[np.ndarray] = []
    ret, distances = 0.0, []
    steps = int(task.episode_length)
    for t in range(1, steps + 1):
        obs, rew, _, _, info = env.step(policy(obs[None])[0])
        ret += float(rew)
        distances.append(info["distance"])
        if t % every == 0:
            frames.append(overlay_text(env.render(), f"MPC step {t:3d}   {t * dt:4.2f} s   "
                                                     f"distance {info['distance']:.3f} m", size=15))
    env.close()
    gif = out / "reacher_mpc.gif"
    size = save_gif(gif, frames, fps=1.0 / (every * dt), colors=128)
    return {"file": gif, "bytes": size, "frames": len(frames), "return": ret, "steps": steps,
            "seconds_shown": steps * dt, "final_distance": float(distances[-1]),
            "min_distance": float(min(distances)), "model_loss": loss,
            "num_sequences": cfg.mpc_num_action_sequences, "horizon": cfg.mpc_horizon,
            "ensemble_size": cfg.ensemble_size, "random_steps": cfg.initial_batch_size,
            "train_steps": cfg.num_agent_train_steps_per_iter, "task_revision": task_revision(cfg.env_id)}


def _commit() -> str:
    """The git commit of the library that made the media ("+dirty" if the tree had changes)."""
    root = MEDIA_DIR.parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "mbrl_lib", "book/media"],
                               cwd=root, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def write_facts(out: Path, key: str, result: dict, seed: int) -> None:
    """Record ``result`` (minus the file) under ``key`` in ``out/media_facts.json``."""
    path = out / "media_facts.json"
    facts = json.loads(path.read_text()) if path.is_file() else {}
    entry = {k: v for k, v in result.items() if k not in ("file", "bytes", "frames")}
    entry.update(seed=seed, commit=_commit(), file=Path(result["file"]).name)
    facts[key] = entry
    path.write_text(json.dumps(facts, indent=2, sort_keys=True) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="seeds data, models, planners and episodes")
    parser.add_argument("--only", choices=["obstacles", "cheetah", "reacher"], help="make just one of the GIFs")
    parser.add_argument("--out", type=Path, default=MEDIA_DIR, help="output folder (default: book/media)")
    parser.add_argument("--threads", type=int, default=2,
                        help="torch threads (default 2; the results depend on it in the last bits)")
    args = parser.parse_args(argv)
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.only in (None, "obstacles"):
        t0 = time.perf_counter()
        r = make_obstacles_gif(args.seed, args.out)
        write_facts(args.out, "obstacles", r, args.seed)
        eps = "; ".join(f"episode {i + 1}: return {e['return']:.1f} in {e['length']} steps, final distance "
                        f"{e['final_distance']:.3f} (goal reached: {e['reached_goal']})"
                        for i, e in enumerate(r["episodes"]))
        print(f"made {r['file']}: {r['bytes'] / 1e6:.2f} MB, {r['frames']} frames; {eps}; "
              f"model loss {r['model_loss']:.4f}; {time.perf_counter() - t0:.0f} s", flush=True)
    if args.only in (None, "cheetah"):
        t0 = time.perf_counter()
        r = make_cheetah_gif(args.seed, args.out)
        write_facts(args.out, "cheetah", r, args.seed)
        print(f"made {r['file']}: {r['bytes'] / 1e6:.2f} MB, {r['frames']} frames; {r['steps']}-step return "
              f"{r['return']:.1f}, mean forward velocity {r['mean_velocity']:.2f} m/s (last 50 steps "
              f"{r['final_velocity']:.2f}), final x {r['x_final']:.2f} m; model loss {r['model_loss']:.4f}; "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    if args.only in (None, "reacher"):
        t0 = time.perf_counter()
        r = make_reacher_gif(args.seed, args.out)
        write_facts(args.out, "reacher", r, args.seed)
        print(f"made {r['file']}: {r['bytes'] / 1e6:.2f} MB, {r['frames']} frames; {r['steps']}-step return "
              f"{r['return']:.1f}, final distance {r['final_distance']:.3f} m (closest {r['min_distance']:.3f}); "
              f"model loss {r['model_loss']:.4f}; {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
