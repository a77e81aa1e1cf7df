"""One entry point for every experiment: config + seed -> run folder.

Example (the smallest shipped experiment, a few minutes on 2 CPU cores):
    >>> from mbrl_lib.experiments import load_config, run_experiment
    >>> rows = run_experiment(load_config("halfcheetah_0_iter"), "runs/cheetah0")  # doctest: +SKIP
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch
import yaml

from mbrl_lib.experiments.common import check_env_id, resolve_device
from mbrl_lib.experiments.config import ExperimentConfig, make_config, save_config
from mbrl_lib.experiments.run_folder import RunFolder, code_version


def default_out_dir(cfg: ExperimentConfig) -> Path:
    return Path("runs") / cfg.name / f"seed{cfg.seed}"


def run_experiment(
    cfg: ExperimentConfig, out: str | Path | None = None, resume: bool = False,
    command: str | None = None,
) -> list[dict]:
    """Run ``cfg`` into the folder ``out`` (default ``runs/<name>/seed<seed>``); returns metrics rows.

    With ``resume`` the run continues after the last checkpointed iteration of ``out``; the
    config stored there is used, and a different ``cfg`` is refused (resuming must not change
    the experiment half-way). ``command`` is recorded in run_info.json (the CLI passes its
    own command line; by default the Python process's).
    """
    cfg.validate()
    out = Path(out) if out is not None else default_out_dir(cfg)
    folder = RunFolder(out)
    if resume:
        if not folder.config_path.exists():
            raise FileNotFoundError(f"--resume {out}: no config.yaml there; is it a run folder?")
        stored = make_config(yaml.safe_load(folder.config_path.read_text()))
        differs = {k: (v, getattr(cfg, k)) for k, v in stored.to_dict().items()
                   if getattr(cfg, k) != v and k not in ("progress", "num_threads", "device")}
        if differs:
            raise ValueError(f"--resume {out}: the config differs from the stored one in {differs}")
        stored.progress, stored.num_threads, stored.device = cfg.progress, cfg.num_threads, cfg.device
        cfg = stored
    # every check that can fail runs before any data is collected
    check_env_id(cfg.env_id)
    device = resolve_device(cfg.device)
    folder.create(resume=resume)
    torch.set_num_threads(cfg.num_threads)
    save_config(cfg, folder.config_path)
    code = code_version()     # of the code that runs now (uncommitted library edits: git_dirty)
    started = time.perf_counter()
    try:
        if cfg.algorithm == "mpc":
            from mbrl_lib.experiments.mpc_loop import run_mpc

            rows = run_mpc(cfg, folder, device, resume)
        else:
            from mbrl_lib.experiments.mbpo_loop import run_mbpo

            rows = run_mbpo(cfg, folder, device, resume)
    finally:
        folder.close()
    info = folder.read_info()
    commands = info.get("commands", [])
    commands.append(command or " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]))
    versions = [*info.get("code_versions", []), code]
    folder.write_info(
        {
            **code,                  # the last invocation's; every invocation's below
            "code_versions": versions,
            # the first command made the run; later ones resumed it
            "command": commands[0],
            "commands": commands,
            "device": str(device),
            "this_invocation_seconds": round(time.perf_counter() - started, 1),
            "wall_seconds": round(rows[-1]["wall_seconds"], 1) if rows else None,
            "iterations_done": len(rows),
        }
    )
    return rows
