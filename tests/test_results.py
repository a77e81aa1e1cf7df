"""The committed full-scale results are well-formed and the report regenerates from them."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from mbrl_lib.campaign.report import compact_report, write_report
from mbrl_lib.campaign.reproduce import BEYOND_ASSIGNMENTS, EXPERIMENTS
from mbrl_lib.campaign.summaries import every_run_finished, run_dirs, summarize, unfinished_runs
from mbrl_lib.configs import make_config
from mbrl_lib.data import storage
from mbrl_lib.experiments.run_folder import (
    COLLECTED_SUFFIX,
    METRIC_COLUMNS,
    RunFolder,
    read_metrics,
    verify_checkpoint,
)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"


def _committed(runs):
    """Run folders that git tracks (a run still going on in this checkout is not checked)."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "results"], capture_output=True,
                             text=True, check=True, timeout=10).stdout.split()
    except (OSError, subprocess.SubprocessError):
        return runs
    tracked = {(ROOT / p).parent for p in out if p.endswith("metrics.csv")}
    return [r for r in runs if r in tracked]


RUNS = _committed(run_dirs(RESULTS))


def test_there_are_committed_results():
    assert RUNS, f"no run folders under {RESULTS}"


@pytest.mark.parametrize("run", RUNS, ids=[f"{r.parent.name}/{r.name}" for r in RUNS])
def test_run_folder_is_complete(run):
    for name in ("config.yaml", "metrics.csv", "run_info.json"):
        assert (run / name).exists(), f"{run} lacks {name}"
    cfg = make_config(yaml.safe_load((run / "config.yaml").read_text()))  # resolves with today's code
    assert run.name == f"seed{cfg.seed}"
    rows = read_metrics(run / "metrics.csv")
    assert rows and set(METRIC_COLUMNS) <= set(rows[0])
    assert [int(r["iteration"]) for r in rows] == list(range(len(rows)))
    assert len(rows) == cfg.num_iters, "an unfinished run is committed"
    info = json.loads((run / "run_info.json").read_text())
    for key in ("command", "mbrl_lib", "git_commit", "torch", "mujoco", "device", "torch_threads", "wall_seconds"):
        assert key in info, f"{run}/run_info.json lacks {key}"
    assert info["command"].startswith("mbrl run "), info["command"]
    label = run.parent.name
    known = {e.label: e for e in EXPERIMENTS + BEYOND_ASSIGNMENTS}   # the assignments' and those past them
    assert label in known, f"{label} is not an experiment of mbrl_lib.campaign.reproduce"
    for override in known[label].overrides:
        key, value = override.split("=")
        assert str(getattr(cfg, key)) == value, (label, key)


def test_committed_folders_hold_small_files_only():
    total = 0
    for path in RESULTS.rglob("*"):
        if path.is_file() and "checkpoints" not in path.parts:
            assert path.stat().st_size < 1_000_000, f"{path} is too big to commit"
            total += path.stat().st_size
    assert total < 20_000_000


UNFINISHED = [r for r, _, _ in unfinished_runs(RESULTS)]


@pytest.mark.parametrize("run", UNFINISHED, ids=[f"{r.parent.name}/{r.name}" for r in UNFINISHED])
def test_an_unfinished_committed_run_can_be_continued(run):
    # what the next `mbrl reproduce` resumes from: one verified checkpoint of at most ~25 MB
    folder = RunFolder(run)
    ckpts = folder.checkpoint_folders()
    assert len(ckpts) == 1, f"{run}: commit exactly one checkpoint, found {[c.name for c in ckpts]}"
    assert verify_checkpoint(ckpts[0]) is None
    size = sum(p.stat().st_size for p in ckpts[0].iterdir())
    assert size < 26_000_000, f"{run}: checkpoint of {size / 1e6:.1f} MB"
    rows = read_metrics(run / "metrics.csv")
    # the checkpoint holds the last iteration in metrics.csv; one taken after the data collection
    # of the next iteration (``<k>-collected``) holds that too, and k is the next row to come
    ckpt = folder.load_checkpoint()
    assert ckpt is not None and ckpt.path == ckpts[0]
    assert ckpt.iteration == len(rows) - 1, "metrics.csv and the checkpoint disagree"
    if ckpt.path.name.endswith(COLLECTED_SUFFIX):
        assert ckpt.collected == len(rows), f"{ckpt.path.name} does not hold iteration {len(rows)}'s data"
    else:
        assert ckpt.collected is None, f"{ckpt.path.name} holds a data collection but is not named so"
    info = json.loads((run / "run_info.json").read_text())
    # stopped at an iteration boundary by its budget, or by a signal at a safe point: either
    # way the checkpoint above is verified (a segment left "running" was killed: look first)
    assert info["segments"] and all(s["stopped"] in ("budget", "finished", "signal") for s in info["segments"])
    # its buffers load in either file layout (mbrl_lib.data.storage reads the older one too)
    for path in ckpt.path.glob("*.npz"):
        rows, _ = storage.read(path)
        assert len(rows["obs"]) == len(rows["next_obs"]) > 0, path


def test_report_regenerates():
    text = write_report(RESULTS)
    assert text.startswith("| experiment |")
    summaries = summarize(RESULTS)
    assert {r.parent.name for r in RUNS} <= {s.experiment for s in summaries}
    for s in summaries:
        assert s.verdict in ("meets", "above the range", "misses", "incomplete", "(no target)", "previous task")
        # a run that planned in bfloat16 says so in the table, even if its folder name does not
        if "bfloat16" in s.planning_dtypes:
            assert "bf16" in s.label or "bfloat16" in s.label
            assert f"| {s.label} |" in text


def test_every_curve_is_summarized_from_its_data():
    from mbrl_lib.campaign.summaries import curve_summaries

    rows = {c.experiment: c for c in curve_summaries(RESULTS)}
    for s in summarize(RESULTS):
        if s.experiment not in rows:
            continue
        c = rows[s.experiment]
        assert c.verdict == s.verdict and c.seeds == tuple(s.seeds)
        assert abs(c.final - float(np.mean(s.final))) < 1e-6            # the mean curve ends at the final mean
        assert abs(c.change - (c.final - c.start)) < 1e-6 and c.best >= max(c.start, c.final)
        algorithm = yaml.safe_load((RESULTS / s.experiment / f"seed{s.seeds[0]}" / "config.yaml").read_text()).get(
            "algorithm", "mpc")
        assert c.first_iteration.startswith("SAC" if algorithm == "mbpo" else "MPC"), s.experiment
    assert "halfcheetah_multi_iter" in rows and "halfcheetah_0_iter" not in rows   # model-only runs have no curve

def test_final_evaluations_and_standard_errors_read_the_run_files(tmp_path):
    from mbrl_lib.campaign.summaries import eval_standard_errors, final_evaluations

    run = tmp_path / "toy_experiment" / "seed2"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump({"seed": 2, "num_eval_trajectories": 5,
                                                     "algorithm": "mpc", "num_iters": 2}))
    (run / "metrics.csv").write_text("iteration,env_steps,eval_return,eval_return_std,wall_seconds\n"
                                     "0,100,-50,8,10\n1,200,-30,6,25\n")
    (run / "run_info.json").write_text(json.dumps({"git_commit": "abc", "cpu_features": ["avx2"]}))
    # population std 8 and 6 of 5 episodes: sample std 8 * sqrt(5/4), standard error that / sqrt(5)
    assert eval_standard_errors(run).tolist() == [4.0, 3.0]
    final = final_evaluations(tmp_path, "toy_experiment")
    assert list(final) == [2]
    f = final[2]
    assert (f.eval_return, f.episode_std, f.episodes, f.wall_seconds) == (-30.0, 6.0, 5, 25.0)
    assert f.standard_error == 3.0 and f.git_commit == "abc" and f.cpu_features == ("avx2",)
    assert final_evaluations(tmp_path, "missing") == {}
    (run / "run_info.json").write_text(json.dumps({"git_commit": "abc"}))  # an older run
    assert final_evaluations(tmp_path, "toy_experiment")[2].cpu_features is None


def test_verdict_of_an_expected_range_and_spread_over_seeds():
    from mbrl_lib.campaign.expectations import EXPECTED
    from mbrl_lib.campaign.summaries import ExperimentSummary, mean_spread

    def summary(finals):
        return ExperimentSummary("halfcheetah_multi_iter", list(range(1, len(finals) + 1)), finals, finals,
                                 75000, [1.0] * len(finals), [], EXPECTED["halfcheetah_multi_iter"],
                                 env_steps_per_seed=(75000,) * len(finals))

    # "about 250 to 350": inside meets, below misses, above is reported as above, not as a match
    assert summary([300.0]).verdict == "meets"
    assert summary([200.0, 240.0]).verdict == "misses"
    assert summary([403.2]).verdict == "above the range"
    assert mean_spread([1.0, 3.0]) == "2.0 ± 1.4"  # sample standard deviation over seeds
    s = ExperimentSummary("obstacles_multi_iter", [1, 2], [-21.0, -22.0], [-20.0, -21.0], 16170, [1.0, 1.0], [],
                          EXPECTED["obstacles_multi_iter"], env_steps_per_seed=(16314, 16170))
    assert s.verdict == "meets" and s.env_steps_text == "16170-16314"


def test_the_cem_expectation_covers_both_iteration_counts():
    from mbrl_lib.campaign.expectations import EXPECTED, expectation_for

    cfg = {"algorithm": "mpc"}
    assert expectation_for("halfcheetah_cem", cfg) is EXPECTED["halfcheetah_cem"]
    assert expectation_for("halfcheetah_cem-cem_num_iters-2", cfg) is EXPECTED["halfcheetah_cem"]
    assert expectation_for("halfcheetah_1_iter", cfg) is None


def test_wall_time_says_when_it_mixes_machines(tmp_path):
    # Two seeds of one experiment made on different CPUs: their mean wall time mixes speeds.
    cfg = {"env_id": "mbrl_lib/Obstacles-v0", "algorithm": "mpc", "num_iters": 1}
    header = "iteration,env_steps,eval_return,iter_seconds,wall_seconds\n"
    for seed, cpu, seconds in ((1, "AMD EPYC", 60.0), (2, "Intel(R) Xeon(R) Processor", 180.0)):
        run = tmp_path / "obstacles_1_iter" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "config.yaml").write_text(yaml.safe_dump({**cfg, "seed": seed}))
        (run / "metrics.csv").write_text(header + f"0,5000,-27.0,{seconds},{seconds}\n")
        (run / "run_info.json").write_text(json.dumps({"segments": [{"cpu": cpu, "cpu_features": ["avx2"]}]}))
    (s,) = summarize(tmp_path)
    assert s.cpus == ("AMD EPYC [avx2]", "Intel(R) Xeon(R) Processor [avx2]")
    assert s.wall_text == "2.0 min (runs on 2 kinds of machine)"
    assert "| 2.0 min (runs on 2 kinds of machine) |" in write_report(tmp_path)
    (tmp_path / "obstacles_1_iter" / "seed2" / "run_info.json").write_text(
        json.dumps({"segments": [{"cpu": "AMD EPYC", "cpu_features": ["avx2"]}]}))
    assert summarize(tmp_path)[0].wall_text == "2.0 min"


def test_seed_runs_lists_every_seed_in_numeric_order(tmp_path):
    from mbrl_lib.campaign.summaries import run_progress, seed_runs

    header = "iteration,env_steps,eval_return\n"
    for seed, rows in ((10, 2), (2, 1), (1, 2)):
        run = tmp_path / "toy" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "config.yaml").write_text(yaml.safe_dump({"seed": seed, "num_iters": 2}))
        (run / "metrics.csv").write_text(header + "".join(f"{i},{100 * (i + 1)},-1\n" for i in range(rows)))
    (tmp_path / "toy" / "seed3").mkdir()  # started, no iteration logged yet: not a run with results
    (tmp_path / "toy" / "seedling").mkdir()  # not a seed folder
    runs = seed_runs(tmp_path, "toy")
    assert [r.name for r in runs] == ["seed1", "seed2", "seed10"]
    assert [run_progress(r) for r in runs] == [(2, 2), (1, 2), (2, 2)]
    assert run_dirs(tmp_path) == [tmp_path / "toy" / "seed1", tmp_path / "toy" / "seed10"]  # finished only
    assert seed_runs(tmp_path, "missing") == []


def test_cumulative_planning_gflop_counts_planned_collection_and_evaluation(tmp_path):
    from mbrl_lib.campaign.summaries import cumulative_planning_gflop

    run = tmp_path / "toy" / "seed1"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump({"seed": 1, "num_eval_trajectories": 2, "num_iters": 3}))
    (run / "metrics.csv").write_text("iteration,env_steps,eval_return,eval_ep_len\n"
                                     "0,100,-5,10\n1,150,-4,20\n2,200,-3,20\n")
    (run / "run_info.json").write_text(json.dumps({"planning": {"model_gflop_per_decision": 0.5}}))
    # iteration 0: random collection, 2 x 10 planned evaluation steps; then 50 collected + 2 x 20 each
    assert cumulative_planning_gflop(run).tolist() == [0.5 * 20, 0.5 * (20 + 90), 0.5 * (20 + 90 + 90)]
    (run / "run_info.json").write_text(json.dumps({"git_commit": "abc"}))
    with pytest.raises(ValueError, match="no 'planning' record"):
        cumulative_planning_gflop(run)


@pytest.mark.parametrize("experiment", ["halfcheetah_cem", "halfcheetah_icem-mpc_num_action_sequences-333"])
def test_committed_cheetah_runs_record_their_planning_compute(experiment):
    from mbrl_lib.campaign.summaries import cumulative_planning_gflop, seed_runs

    runs = seed_runs(RESULTS, experiment)
    if not runs:
        pytest.skip(f"no committed {experiment} run")
    for run in runs:
        total = cumulative_planning_gflop(run)
        assert np.all(np.diff(total) > 0), run  # every iteration plans


def test_a_runs_code_paths_hold_its_own_config_chain_only():
    from mbrl_lib.campaign.provenance import code_paths

    paths = code_paths({"env_id": "mbrl_lib/Reacher7DOF-v0", "name": "reacher_ablation", "algorithm": "mpc"})
    assert "mbrl_lib/envs/reacher7dof.py" in paths and "mbrl_lib/planning" in paths
    assert {p for p in paths if p.startswith("mbrl_lib/configs/") and p.endswith(".yaml")} == {
        "mbrl_lib/configs/reacher_ablation.yaml", "mbrl_lib/configs/reacher_multi_iter.yaml"}   # its base
    # a config that is not shipped (a YAML elsewhere, or a renamed one): every config counts
    assert "mbrl_lib/configs" in code_paths({"name": "my_own_experiment"})


def test_the_commands_of_runs_are_listed_collapsed():
    from mbrl_lib.campaign.report import commands_dropdown

    runs = [(f"{r.parent.name}/{r.name}", r) for r in run_dirs(RESULTS)[:3]]
    text = commands_dropdown(runs)
    assert text.startswith("````{admonition} The commands that made these runs\n:class: dropdown\n```text\n")
    for label, run in runs:
        command = json.loads((run / "run_info.json").read_text())["command"]
        assert f"# {label} (finished" in text and f"\n{command}\n" in text
    assert commands_dropdown([]) == ""


def test_every_run_finished_reads_the_state_of_the_results_folder(tmp_path):
    # what the browser test uses to decide whether the book may still speak of runs to come
    def make(experiment, seed, done, wanted=2):
        run = tmp_path / experiment / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "config.yaml").write_text(f"num_iters: {wanted}\nseed: {seed}\n")
        rows = "".join(f"{i},0.0\n" for i in range(done))
        (run / "metrics.csv").write_text("iteration,eval_return\n" + rows)

    for seed in (1, 2, 3):
        make("a", seed, 2)
    make("b", 1, 2)
    make("b", 2, 2)
    assert every_run_finished(tmp_path, ["a"])
    assert not every_run_finished(tmp_path, ["a", "b"])          # b's seed 3 is missing
    make("b", 3, 1)
    assert not every_run_finished(tmp_path, ["a"])               # b/seed3 is unfinished
    (tmp_path / "b" / "seed3" / "metrics.csv").write_text("iteration,eval_return\n0,0.0\n1,0.0\n")
    assert every_run_finished(tmp_path, ["a", "b"])


def test_the_compact_report_has_three_columns_and_the_full_reports_verdicts():
    compact = compact_report(RESULTS).splitlines()
    assert compact[0] == "| experiment | final (mean ± sd over seeds) | verdict |"
    rows = [line.strip("| ").split(" | ") for line in compact[2:]]
    assert all(len(r) == 3 for r in rows)
    verdicts = {s.label: s.verdict for s in summarize(RESULTS)}
    assert {r[0]: r[2] for r in rows} == verdicts
