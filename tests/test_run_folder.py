"""Run folders that lose nothing: time budgets, verified checkpoints, refusals, provenance."""

import json

import pytest
import yaml

from mbrl_lib.campaign import reproduce
from mbrl_lib.experiments import budget as budget_module
from mbrl_lib.experiments import load_config, run_experiment
from mbrl_lib.experiments.budget import estimate_collection_seconds, estimate_iteration_seconds
from mbrl_lib.experiments.run_folder import CheckpointError, RunFolder, read_metrics
from mbrl_lib.experiments.run_lock import LOCK_FILE

TINY = [
    "initial_batch_size=200", "batch_size=40", "num_agent_train_steps_per_iter=5", "hidden_size=16",
    "mpc_num_action_sequences=32", "mpc_horizon=3", "num_eval_trajectories=2", "ep_len=20",
    "num_envs=2", "progress=false", "num_threads=1", "train_batch_size=32",
]
KEYS = ("env_steps", "dynamics_loss", "eval_return", "eval_return_min", "eval_return_max", "buffer_size")


def tiny(iters=3):
    return load_config("obstacles_1_iter", TINY + [f"num_iters={iters}"])


def same_metrics(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for key in KEYS:
            assert x[key] == pytest.approx(y[key], rel=1e-6, abs=1e-7), key


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    return read_metrics_after(run_experiment(tiny(), out), out)


def read_metrics_after(rows, out):
    assert len(rows) == len(read_metrics(out / "metrics.csv"))
    return read_metrics(out / "metrics.csv")


def stop_after(monkeypatch, n_rows):
    """Make the budget refuse the iteration after ``n_rows`` finished ones (a 1 h budget), its
    data collection included."""
    for name in ("estimate_iteration_seconds", "estimate_collection_seconds"):
        real = getattr(budget_module, name)
        monkeypatch.setattr(budget_module, name,
                            lambda cfg, rows, real=real: 2 * 3600.0 if len(rows) >= n_rows else real(cfg, rows))


def test_budget_stops_at_an_iteration_boundary_and_resume_gives_the_same_run(tmp_path, monkeypatch, capsys,
                                                                             uninterrupted):
    out = tmp_path / "run"
    stop_after(monkeypatch, 1)
    rows = run_experiment(tiny(), out, hours=1.0)
    assert len(rows) == 1
    err = capsys.readouterr().err
    assert "stopped after iteration 0 of 3" in err and f"mbrl run --resume {out}" in err
    assert [p.name for p in RunFolder(out).checkpoint_folders()] == ["000000"]
    info = json.loads((out / "run_info.json").read_text())
    assert info["segments"][0]["stopped"] == "budget" and info["segments"][0]["iterations_done"] == 1
    monkeypatch.undo()
    run_experiment(tiny(), out, resume=True, command="mbrl run --resume X")
    same_metrics(read_metrics(out / "metrics.csv"), uninterrupted)
    info = json.loads((out / "run_info.json").read_text())
    assert [s["stopped"] for s in info["segments"]] == ["budget", "finished"]
    assert [s["start_iteration"] for s in info["segments"]] == [0, 1]
    assert info["commands"][1] == "mbrl run --resume X" and info["iterations_done"] == 3
    for seg in info["segments"]:
        for key in ("git_commit", "git_dirty", "cpu", "cpu_features", "torch_threads", "started", "ended"):
            assert key in seg, key


def test_budget_can_stop_between_collection_and_training_and_resume_gives_the_same_run(
        tmp_path, monkeypatch, capsys, uninterrupted):
    out = tmp_path / "run"
    # after one finished iteration: the collection is estimated at nothing, the whole at 2 h,
    # so with a 1 h budget the collection of iteration 1 runs and its training does not fit
    real = budget_module.estimate_iteration_seconds
    monkeypatch.setattr(budget_module, "estimate_iteration_seconds",
                        lambda cfg, rows: 2 * 3600.0 if len(rows) >= 1 else real(cfg, rows))
    monkeypatch.setattr(budget_module, "estimate_collection_seconds", lambda cfg, rows: 0.0)
    rows = run_experiment(tiny(), out, hours=1.0)
    assert len(rows) == 1
    err = capsys.readouterr().err
    assert "stopped inside iteration 1 of 3, after its data collection" in err
    assert "the training and evaluation of iteration 1 is estimated at 138.0 min" in err
    folder = RunFolder(out)
    assert [p.name for p in folder.checkpoint_folders()] == ["000001-collected"]
    ckpt = folder.load_checkpoint()
    assert (ckpt.iteration, ckpt.collected) == (0, 1)
    assert len(read_metrics(out / "metrics.csv")) == 1          # no row for the half iteration
    # the buffer holds iteration 1's data: 200 random steps + 40 planned ones
    assert ckpt.state["env_steps"] == 240 == uninterrupted[1]["env_steps"]
    info = json.loads((out / "run_info.json").read_text())
    assert info["segments"][0]["collected_iteration"] == 1 and info["segments"][0]["iterations_done"] == 1
    monkeypatch.undo()
    run_experiment(tiny(), out, resume=True)
    got = read_metrics(out / "metrics.csv")
    same_metrics(got, uninterrupted)
    assert got[1]["train_return"] == pytest.approx(uninterrupted[1]["train_return"], rel=1e-6)
    assert got[1]["iter_seconds"] >= got[1]["collect_seconds"] > 0
    info = json.loads((out / "run_info.json").read_text())
    assert [s["start_iteration"] for s in info["segments"]] == [0, 1]
    assert info["segments"][1]["resumed_from_checkpoint"] == "000001-collected"
    assert [s["stopped"] for s in info["segments"]] == ["budget", "finished"]


def test_checkpoint_folders_are_ordered_by_the_point_of_the_run(tmp_path):
    folder = RunFolder(tmp_path)
    for name in ("000001", "000002-collected", "000002", ".tmp-000003", "000003-other", "12", "notes"):
        (tmp_path / "checkpoints" / name).mkdir(parents=True)
    assert [p.name for p in folder.checkpoint_folders()] == ["000002", "000002-collected", "000001"]


def test_estimate_after_a_random_data_iteration_counts_the_planned_collection():
    cfg = tiny()
    rows = [{"iteration": 0, "iter_seconds": 10.0, "eval_seconds": 8.0, "eval_ep_len": 20.0}]
    # 8 s for 2 x 20 planned evaluation steps -> 40 planned collection steps cost 8 s more
    assert estimate_iteration_seconds(cfg, rows) == pytest.approx(18.0)
    assert estimate_iteration_seconds(cfg, rows + [{"iteration": 1, "iter_seconds": 21.0}]) == 21.0
    assert estimate_iteration_seconds(cfg, []) == 0.0
    # the collection half: the 8 s of planned steps plus the random collection's own 0.5 s
    rows[0]["collect_seconds"] = 0.5
    assert estimate_collection_seconds(cfg, rows) == pytest.approx(8.5)
    later = rows + [{"iteration": 1, "iter_seconds": 21.0, "collect_seconds": 9.0}]
    assert estimate_collection_seconds(cfg, later) == 9.0
    assert estimate_collection_seconds(cfg, [{"iteration": 1, "iter_seconds": 21.0}]) == 21.0  # unknown: all


def test_run_info_is_written_at_the_start(tmp_path, monkeypatch):
    from mbrl_lib.algorithms import mpc as mpc_loop

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(mpc_loop, "evaluate", boom)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(tiny(), tmp_path / "run", command="mbrl run first")
    info = json.loads((tmp_path / "run" / "run_info.json").read_text())
    assert info["command"] == "mbrl run first" and info["segments"][0]["stopped"] == "signal"
    assert info["segments"][0]["signal"] == "SIGINT"   # a plain KeyboardInterrupt is Ctrl-C
    assert info["config_sha256"]
    monkeypatch.undo()
    # no checkpoint yet: resume starts from iteration 0 and keeps the original command
    rows = run_experiment(tiny(), tmp_path / "run", resume=True, command="mbrl run again")
    info = json.loads((tmp_path / "run" / "run_info.json").read_text())
    assert len(rows) == 3 and info["command"] == "mbrl run first"
    assert info["commands"] == ["mbrl run first", "mbrl run again"]


def test_a_damaged_checkpoint_is_named_and_the_previous_one_is_used(tmp_path, capsys, uninterrupted):
    out = tmp_path / "run"
    run_experiment(tiny(), out)
    folder = RunFolder(out)
    assert [p.name for p in folder.checkpoint_folders()] == ["000002", "000001"]
    state = out / "checkpoints" / "000002" / "state.pt"
    data = bytearray(state.read_bytes())
    data[len(data) // 2] ^= 0xFF                      # one garbled byte inside the file
    state.write_bytes(bytes(data))
    ckpt = folder.load_checkpoint()
    assert ckpt.iteration == 1
    err = capsys.readouterr().err
    assert f"{state}: its SHA-256 differs" in err and "previous checkpoint" in err
    # the previous one is damaged too (truncated): both are named, nothing is loaded silently
    buf = out / "checkpoints" / "000001" / "buffer.npz"
    buf.write_bytes(buf.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="000002/state.pt.*000001/buffer.npz: 100 bytes"):
        folder.load_checkpoint()


def test_resume_after_a_damaged_newest_checkpoint_recomputes_the_same_run(tmp_path, uninterrupted):
    out = tmp_path / "run"
    run_experiment(tiny(), out)
    (out / "checkpoints" / "000002" / "buffer.npz").write_bytes(b"")      # zero-length file
    # the run looks unfinished to the loop only through the checkpoint it resumes from
    run_experiment(tiny(), out, resume=True)
    same_metrics(read_metrics(out / "metrics.csv"), uninterrupted)


def test_a_write_interrupted_before_its_publishing_rename_is_ignored(tmp_path):
    out = tmp_path / "run"
    run_experiment(tiny(2), out)
    half = out / "checkpoints" / ".tmp-000002"
    half.mkdir()
    (half / "state.pt").write_bytes(b"partial")
    folder = RunFolder(out)
    assert folder.load_checkpoint().iteration == 1
    folder.save_checkpoint(2, {"iteration": 2}, {})
    assert not half.exists() and [p.name for p in folder.checkpoint_folders()] == ["000002", "000001"]


@pytest.mark.parametrize("present", ["metrics.csv", "config.yaml", "run_info.json"])
def test_a_new_run_never_writes_into_a_folder_that_holds_one(tmp_path, present):
    out = tmp_path / "committed"
    out.mkdir()
    (out / present).write_text("kept\n")
    with pytest.raises(FileExistsError, match=f"holds a run .*{present}.*--resume .*fresh folder"):
        run_experiment(tiny(1), out)
    assert (out / present).read_text() == "kept\n"
    # nothing else was written; the lock file the refused run held is left empty
    assert sorted(p.name for p in out.iterdir()) == sorted([present, LOCK_FILE])
    assert (out / LOCK_FILE).read_text() == ""


def budget_stopped_run(tmp_path, monkeypatch):
    """A run folder stopped by its time budget after iteration 0 (the budget is restored)."""
    out = tmp_path / "run"
    stop_after(monkeypatch, 1)
    run_experiment(tiny(), out, hours=1.0)
    monkeypatch.undo()
    return out


def test_an_edited_config_is_refused_on_resume(tmp_path, monkeypatch):
    out = budget_stopped_run(tmp_path, monkeypatch)
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    cfg["mpc_horizon"] = 5
    (out / "config.yaml").write_text(yaml.safe_dump(cfg))
    from mbrl_lib.experiments import ConfigError

    with pytest.raises(ConfigError, match="differs from the one the run started with .config.yaml was edited.*fresh folder"):
        run_experiment(load_config(out / "config.yaml"), out, resume=True)


def test_a_finished_run_can_drop_its_checkpoints(tmp_path, capsys):
    out = tmp_path / "run"
    rows = run_experiment(tiny(2), out, discard_checkpoint_when_done=True)
    assert not (out / "checkpoints").exists() and (out / "metrics.csv").exists()
    assert run_experiment(tiny(2), out, resume=True) == read_metrics(out / "metrics.csv")
    assert "done already" in capsys.readouterr().out and len(rows) == 2


def test_reproduce_with_a_budget_keeps_one_checkpoint_and_continues(tmp_path, monkeypatch, uninterrupted):
    monkeypatch.setattr(reproduce, "EXPERIMENTS", [
        reproduce.Experiment("tiny", "obstacles_1_iter", tuple(TINY) + ("num_iters=3",))])
    stop_after(monkeypatch, 2)
    assert reproduce.reproduce(tmp_path, hours=1.0) == 0
    out = tmp_path / "tiny" / "seed1"
    assert reproduce.status(out, 3) == "partial"
    assert [p.name for p in RunFolder(out).checkpoint_folders()] == ["000001"]
    monkeypatch.setattr(budget_module, "estimate_iteration_seconds", lambda cfg, rows: 0.0)
    assert reproduce.reproduce(tmp_path) == 0
    assert reproduce.status(out, 3) == "done" and not (out / "checkpoints").exists()
    same_metrics(read_metrics(out / "metrics.csv"), uninterrupted)
    info = json.loads((out / "run_info.json").read_text())
    assert info["command"].startswith("mbrl run obstacles_1_iter --seed 1")
    assert info["commands"][1].startswith(f"mbrl run --resume {out}")


def test_report_marks_runs_made_on_a_previous_task_and_lists_unfinished_ones(tmp_path, monkeypatch):
    from mbrl_lib.campaign.report import write_report
    from mbrl_lib.campaign.summaries import summarize
    from mbrl_lib.cli import main as mbrl

    results = tmp_path / "results"
    run_experiment(tiny(2), results / "obstacles_1_iter" / "seed1")
    old = results / "obstacles_multi_iter" / "seed1"
    run_experiment(tiny(2), old)
    info = json.loads((old / "run_info.json").read_text())
    info["task_revision"] = 1                        # as a run made before the faithful task
    (old / "run_info.json").write_text(json.dumps(info))
    stop_after(monkeypatch, 1)
    run_experiment(tiny(3), results / "reacher_multi_iter" / "seed1", hours=1.0)   # unfinished
    verdicts = {s.experiment: (s.verdict, s.label) for s in summarize(results)}
    assert verdicts["obstacles_multi_iter"] == ("previous task", "obstacles_multi_iter (previous task definition)")
    assert verdicts["obstacles_1_iter"][0] in ("meets", "misses") and "reacher_multi_iter" not in verdicts
    text = write_report(results, details=True)
    assert "reacher_multi_iter/seed1: 1 of 3 iterations (resumes from checkpoint 000000" in text
    assert "| obstacles_1_iter/seed1 |" in text and "### obstacles_1_iter/seed1" in text
    stats = text.split("### obstacles_1_iter/seed1")[1]
    assert "| 0 | 200 |" in stats and "n/a" not in stats.split("###")[0]   # min and max recorded
    assert mbrl(["report", str(tmp_path / "nowhere")]) == 2


def test_report_names_the_runs_made_before_min_and_max_were_recorded(tmp_path):
    import csv

    from mbrl_lib.campaign.report import write_report

    results = tmp_path / "results"
    new, old = results / "obstacles_1_iter" / "seed1", results / "obstacles_1_iter" / "seed2"
    run_experiment(tiny(1), new)
    run_experiment(tiny(1), old)
    rows = read_metrics(old / "metrics.csv")
    columns = [k for k in rows[0] if k not in ("eval_return_min", "eval_return_max")]
    with open(old / "metrics.csv", "w", newline="") as f:   # as written before the two columns existed
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    text = write_report(results, details=True)
    assert "recorded the minimum and maximum (obstacles_1_iter/seed2); making it again" in text
    assert text.split("### obstacles_1_iter/seed2")[1].count("n/a") == 2
    assert "n/a" not in text.split("### obstacles_1_iter/seed1")[1].split("###")[0]
    old.rename(tmp_path / "elsewhere")
    assert "before metrics.csv recorded" not in write_report(results, details=True)


def test_a_resume_on_a_redefined_task_is_refused(tmp_path, monkeypatch):
    from mbrl_lib.experiments import ConfigError

    out = budget_stopped_run(tmp_path, monkeypatch)
    info = json.loads((out / "run_info.json").read_text())
    info["task_revision"] = 1
    (out / "run_info.json").write_text(json.dumps(info))
    with pytest.raises(ConfigError, match="started on revision 1 of mbrl_lib/Obstacles-v0"):
        run_experiment(tiny(), out, resume=True)


def test_iteration_statistics_are_those_of_the_evaluation_episodes(tmp_path, monkeypatch):
    from mbrl_lib.algorithms import mpc as mpc_loop
    from mbrl_lib.campaign.summaries import iteration_statistics

    seen = []
    real = mpc_loop.evaluate

    def spy(*args, **kwargs):
        ev = real(*args, **kwargs)
        seen.append(ev.returns.copy())
        return ev

    monkeypatch.setattr(mpc_loop, "evaluate", spy)
    run_experiment(tiny(2), tmp_path / "run")
    stats = iteration_statistics(tmp_path / "run")
    for row, returns in zip(stats, seen, strict=True):
        assert row["average"] == pytest.approx(returns.mean(), abs=1e-4)
        assert row["std"] == pytest.approx(returns.std(), abs=1e-4)
        assert row["min"] == pytest.approx(returns.min(), abs=1e-4)
        assert row["max"] == pytest.approx(returns.max(), abs=1e-4)


def test_experiment_one_is_its_own_row_also_while_its_run_goes_on(tmp_path, monkeypatch):
    from mbrl_lib.campaign.report import write_report

    out = tmp_path / "halfcheetah_multi_iter" / "seed1"
    stop_after(monkeypatch, 1)
    cfg = load_config("halfcheetah_multi_iter", TINY + ["num_iters=3"])
    rows = run_experiment(cfg, out, hours=1.0)
    assert len(rows) == 1
    row = next(line for line in write_report(tmp_path).splitlines() if "iteration 0" in line)
    assert row.startswith("| halfcheetah_multi_iter, iteration 0 (random data only)")
    assert f"{rows[0]['eval_return']:.1f}" in row and "(no target)" in row


def test_changed_since_counts_modified_files_but_not_files_added_later():
    # 3ebb5bf is the last commit before models/inference.py was split out of dynamics.py:
    # since then dynamics.py changed (it affects runs made there), inference.py is new.
    from mbrl_lib.experiments.git_provenance import changed_since

    changed = changed_since("3ebb5bf", ("mbrl_lib/models",))
    if changed is None:
        pytest.skip("not a git checkout with the full history")
    assert "mbrl_lib/models/dynamics.py" in changed
    assert "mbrl_lib/models/inference.py" not in changed
    assert changed_since("0000000000000000000000000000000000000000", ("mbrl_lib",)) is None


def test_changed_since_ignores_comments_docstrings_and_yaml_layout_but_not_code(tmp_path):
    import subprocess

    from mbrl_lib.experiments.git_provenance import changed_since

    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True, text=True).stdout

    (tmp_path / "pkg").mkdir()
    files = {"doc.py": 'def f(x):\n    """Old words."""\n    return x + 1\n',
             "code.py": "def g(x):\n    return x + 1\n",
             "cfg.yaml": "lr: 0.001\nhidden: [250, 250]\n",
             "cfg2.yaml": "lr: 0.001\n",
             "gone.py": "X = 1\n"}
    for name, text in files.items():
        (tmp_path / "pkg" / name).write_text(text)
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "the run was made here")
    commit = git("rev-parse", "HEAD").strip()
    assert changed_since(commit, ("pkg",), root=tmp_path) == []
    (tmp_path / "pkg" / "doc.py").write_text('def f(x):\n    """New words."""\n    # why\n\n    return (x + 1)\n')
    (tmp_path / "pkg" / "code.py").write_text("def g(x):\n    return x + 2\n")
    (tmp_path / "pkg" / "cfg.yaml").write_text("# the assignment's\nlr: 1.0e-3\nhidden:\n  - 250\n  - 250\n")
    (tmp_path / "pkg" / "cfg2.yaml").write_text("lr: 0.01\n")
    (tmp_path / "pkg" / "gone.py").unlink()
    (tmp_path / "pkg" / "new.py").write_text("Y = 2\n")
    assert changed_since(commit, ("pkg",), root=tmp_path) == ["pkg/cfg2.yaml", "pkg/code.py", "pkg/gone.py"]
    # Between two commits (a run continued at a later commit) the same rules hold.
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "the run went on here")
    later = git("rev-parse", "HEAD").strip()
    (tmp_path / "pkg" / "code.py").write_text("def g(x):\n    return x + 3\n")   # after both: not between
    assert changed_since(commit, ("pkg",), root=tmp_path, until=later) == ["pkg/cfg2.yaml", "pkg/code.py",
                                                                          "pkg/gone.py"]
    assert changed_since(later, ("pkg",), root=tmp_path, until=later) == []
    assert changed_since(later, ("pkg",), root=tmp_path) == ["pkg/code.py"]


def test_provenance_lists_what_changed_between_the_segments_of_a_run(tmp_path):
    # A run begun at 3ebb5bf and continued at 5b435ce (both in this repository's history):
    # dynamics.py changed between them, so the later iterations ran other model code.
    from mbrl_lib.campaign.provenance import provenance, provenance_table
    from mbrl_lib.experiments.git_provenance import changed_since

    if changed_since("3ebb5bf", ("mbrl_lib/models",), until="5b435ce") is None:
        pytest.skip("not a git checkout with the full history")
    run = tmp_path / "halfcheetah_multi_iter" / "seed1"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("env_id: mbrl_lib/HalfCheetah-v0\nalgorithm: mpc\nnum_iters: 1\n")
    segments = [{"git_commit": c, "git_dirty": False, "cpu": "AMD EPYC", "cpu_features": ["avx2"]}
                for c in ("3ebb5bf11181f3c3fc2d97a5532d88ba194df766", "5b435ce26e2ba643898fae55d12d90bb4605cb32")]
    (run / "run_info.json").write_text(json.dumps({"segments": segments}))
    p = provenance(run)
    assert "mbrl_lib/models/dynamics.py" in p.changed_between_segments
    assert "mbrl_lib/envs/obstacles.py" not in p.changed_between_segments   # not the cheetah's code
    one = tmp_path / "one"
    one.mkdir()
    (one / "config.yaml").write_text((run / "config.yaml").read_text())
    (one / "run_info.json").write_text(json.dumps({"segments": segments[:1] * 2}))
    assert provenance(one).changed_between_segments == ()
    (run / "metrics.csv").write_text("iteration,eval_return\n0,1.0\n")        # finished: in the table
    row = next(line for line in provenance_table(tmp_path).splitlines() if "seed1" in line)
    assert "3ebb5bf1, 5b435ce2" in row and "between its segments:" in row and "models/dynamics.py" in row
