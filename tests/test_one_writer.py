"""One writer per run folder, storage failures as one clear line, graceful stops, paused time.

Most of these start real ``mbrl`` processes: a lock, a signal or a SIGSTOP only means what it
means between processes.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from mbrl_lib import clock
from mbrl_lib.cli import main as mbrl
from mbrl_lib.experiments import load_config, run_experiment, run_lock
from mbrl_lib.experiments.run_folder import read_metrics

TINY = [
    "initial_batch_size=200", "batch_size=40", "num_agent_train_steps_per_iter=5", "hidden_size=16",
    "mpc_num_action_sequences=32", "mpc_horizon=3", "num_eval_trajectories=2", "ep_len=20",
    "num_envs=2", "progress=false", "num_threads=1", "train_batch_size=32",
]
KEYS = ("env_steps", "dynamics_loss", "eval_return", "buffer_size")
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

# `mbrl` with every evaluation slowed by SLOW seconds (argv[1]), so that a run lasts long
# enough to be caught in the middle; the numbers it writes are the plain run's.
SLOW_DRIVER = textwrap.dedent('''
    import sys, time
    from mbrl_lib.algorithms import mpc as mpc_loop
    real = mpc_loop.evaluate
    def slow(*a, **k):
        time.sleep(float(sys.argv[1]))
        return real(*a, **k)
    mpc_loop.evaluate = slow
    from mbrl_lib.cli import main
    sys.exit(main(sys.argv[2:]))
''')


def run_args(out: Path, iters: int) -> list[str]:
    return ["run", "obstacles_1_iter", "--out", str(out)] + sum((["--set", o] for o in TINY), []) + [
        "--set", f"num_iters={iters}"]


def start_slow(tmp_path: Path, slow: float, args: list[str]) -> subprocess.Popen:
    driver = tmp_path / "slow_driver.py"
    driver.write_text(SLOW_DRIVER)
    return subprocess.Popen([sys.executable, str(driver), str(slow), *args], env=ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def wait_for(condition, seconds: float = 120.0, what: str = "") -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def rows_done(out: Path) -> int:
    return len(read_metrics(out / "metrics.csv")) if (out / "metrics.csv").exists() else 0


def same_metrics(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for key in KEYS:
            if not (np.isnan(x[key]) and np.isnan(y[key])):
                assert x[key] == pytest.approx(y[key], rel=1e-6, abs=1e-7), key


def leftovers(out: Path) -> list[str]:
    """Temporary files and folders of interrupted writes anywhere in a run folder."""
    return sorted(str(p.relative_to(out)) for p in out.rglob("*")
                  if p.name.endswith(".tmp") or p.name.startswith(".tmp-"))


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """Metrics of the plain 3- and 6-iteration tiny runs, made once, in this process."""
    out = {}
    for iters in (3, 6):
        folder = tmp_path_factory.mktemp(f"plain{iters}") / "run"
        run_experiment(load_config("obstacles_1_iter", TINY + [f"num_iters={iters}"]), folder)
        out[iters] = read_metrics(folder / "metrics.csv")
    return out


# --------------------------------------------------------------------------- the lock
@pytest.mark.slow  # real processes or a run made in a fixture: make test runs it, make test-fast does not
def test_the_lock_names_its_holder_and_nests_within_a_process(tmp_path):
    folder = tmp_path / "run"
    assert run_lock.holder(folder) is None
    with run_lock.hold(folder):
        who = run_lock.holder(folder)
        assert who["pid"] == os.getpid() and who["host"]
        with run_lock.hold(folder):                 # the same process may take it again
            assert run_lock.holder(folder)["pid"] == os.getpid()
        assert run_lock.holder(folder) is not None   # still held by the outer block
        # another process cannot take it, and sees who holds it
        probe = subprocess.run([sys.executable, "-c", textwrap.dedent(f'''
            from mbrl_lib.experiments import run_lock
            try:
                with run_lock.hold({str(folder)!r}):
                    print("taken")
            except run_lock.RunLocked as err:
                print("refused:", err)
        ''')], env=ENV, capture_output=True, text=True, timeout=60)
        assert probe.stdout.startswith("refused:") and f"pid {os.getpid()}" in probe.stdout, probe
    assert run_lock.holder(folder) is None


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
def test_two_resumes_of_one_folder_one_runs_the_other_exits_2_naming_the_holder(tmp_path, uninterrupted):
    out = tmp_path / "run"
    first = start_slow(tmp_path, 0.6, run_args(out, 3))
    try:
        wait_for(lambda: run_lock.holder(out) is not None and (out / "config.yaml").exists(), what="the lock")
        second = subprocess.run([sys.executable, "-m", "mbrl_lib.cli", "run", "--resume", str(out)],
                                env=ENV, capture_output=True, text=True, timeout=120)
        assert first.poll() is None                  # the second one did not wait for the first
        assert second.returncode == 2, second.stderr
        assert second.stderr.count("\n") == 1 and "Traceback" not in second.stderr
        assert f"is being written by pid {first.pid} on host " in second.stderr
        _, err = first.communicate(timeout=120)
        assert first.returncode == 0, err[-2000:]
    finally:
        first.kill()
    info = json.loads((out / "run_info.json").read_text())
    assert len(info["segments"]) == 1 and info["segments"][0]["stopped"] == "finished"
    same_metrics(read_metrics(out / "metrics.csv"), uninterrupted[3])


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
def test_kill_9_of_the_holder_leaves_no_stale_lock(tmp_path, uninterrupted):
    out = tmp_path / "run"
    holder = start_slow(tmp_path, 0.6, run_args(out, 3))
    wait_for(lambda: rows_done(out) >= 1, what="iteration 0")
    os.kill(holder.pid, signal.SIGKILL)
    holder.communicate(timeout=60)
    assert holder.returncode == -9
    assert (out / run_lock.LOCK_FILE).exists() and run_lock.holder(out) is None   # the kernel let go
    started = time.monotonic()
    resumed = subprocess.run([sys.executable, "-m", "mbrl_lib.cli", "run", "--resume", str(out)],
                             env=ENV, capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert time.monotonic() - started < 60                        # it did not wait for anything
    same_metrics(read_metrics(out / "metrics.csv"), uninterrupted[3])


QUEUE_DRIVER = textwrap.dedent('''
    import sys, time
    from mbrl_lib.algorithms import mpc as mpc_loop
    from mbrl_lib.campaign import reproduce
    from mbrl_lib.campaign.reproduce import Experiment
    TINY = sys.argv[2].split()
    reproduce.EXPERIMENTS[:] = [Experiment(f"tiny_{n}", "obstacles_1_iter", tuple(TINY)) for n in "abc"]
    slow = float(sys.argv[1])
    real = mpc_loop.evaluate
    def slowed(*a, **k):
        time.sleep(slow)
        return real(*a, **k)
    mpc_loop.evaluate = slowed
    from mbrl_lib.cli import main
    sys.exit(main(["reproduce", "--results", sys.argv[3]]))
''')


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
def test_two_reproduce_queues_in_one_results_folder_make_each_run_once(tmp_path):
    driver = tmp_path / "queue_driver.py"
    driver.write_text(QUEUE_DRIVER)
    tiny = " ".join(TINY + ["num_iters=3"])
    shared, alone = tmp_path / "shared", tmp_path / "alone"
    queues = [subprocess.Popen([sys.executable, str(driver), "0.4", tiny, str(shared)], env=ENV, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    outputs = [q.communicate(timeout=300) for q in queues]
    for q, (_, err) in zip(queues, outputs, strict=True):
        assert q.returncode == 0, err[-2000:]
    said = outputs[0][0] + outputs[1][0]
    assert "[locked ]" in said            # the queues did meet on a run, and one left it to the other
    single = subprocess.run([sys.executable, str(driver), "0", tiny, str(alone)], env=ENV,
                            capture_output=True, text=True, timeout=300)
    assert single.returncode == 0, single.stderr[-2000:]
    for name in ("tiny_a", "tiny_b", "tiny_c"):
        info = json.loads((shared / name / "seed1" / "run_info.json").read_text())
        assert len(info["segments"]) == 1 and info["segments"][0]["stopped"] == "finished", name   # made once
        same_metrics(read_metrics(shared / name / "seed1" / "metrics.csv"),
                     read_metrics(alone / name / "seed1" / "metrics.csv"))


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
def test_report_and_plot_read_a_locked_run_and_mark_it_under_way(tmp_path, capsys):
    from mbrl_lib.campaign.report import unfinished_table
    from mbrl_lib.experiments.plots import _label_of

    results = tmp_path / "results"
    run_experiment(load_config("obstacles_1_iter", TINY + ["num_iters=1"]), results / "done_one" / "seed1")
    out = results / "obstacles_1_iter" / "seed1"
    writer = start_slow(tmp_path, 2.0, run_args(out, 6))
    try:
        wait_for(lambda: rows_done(out) >= 1, what="iteration 0")
        started = time.monotonic()
        assert f"under way now, pid {writer.pid} on host " in unfinished_table(results)
        assert mbrl(["report", str(results), "--details"]) == 0
        assert f"under way now, pid {writer.pid}" in capsys.readouterr().out
        assert _label_of(out).endswith(", under way)")
        assert mbrl(["plot", str(out), "--output", str(tmp_path / "curves.png")]) == 0
        assert time.monotonic() - started < 20 and writer.poll() is None    # read while it writes
    finally:
        writer.kill()
        writer.communicate(timeout=60)
    assert "under way" not in unfinished_table(results)      # the killed writer holds nothing


# ------------------------------------------------------------------- storage failures
@pytest.mark.slow  # real processes or a run made in a fixture: make test runs it, make test-fast does not
@pytest.mark.parametrize("where", ["buffer", "state", "run_info", "metrics", "plot"])
def test_a_failed_write_is_one_line_leaves_no_temporary_and_resumes(where, tmp_path, capsys, monkeypatch,
                                                                   uninterrupted):
    """Writes made to fail with ENOSPC at iteration 1, in each of the run folder's writers."""
    from mbrl_lib.data.buffer import ReplayBuffer
    from mbrl_lib.experiments import run_folder

    out = tmp_path / "run"
    full = OSError(errno.ENOSPC, "No space left on device")

    def after_first_iteration() -> bool:
        return (out / "checkpoints" / "000000").exists()

    if where == "buffer":
        real_save = ReplayBuffer.save

        def save(self, path):
            if "000001" in str(path):
                Path(path).write_bytes(b"half a buffer")
                raise full
            return real_save(self, path)
        monkeypatch.setattr(ReplayBuffer, "save", save)
    elif where in ("state", "run_info", "metrics"):
        target = {"state": "state.pt", "run_info": "run_info.tmp", "metrics": "metrics.tmp"}[where]
        real = {"state": Path.write_bytes, "run_info": Path.write_text}.get(where)
        if where == "metrics":
            real_open = Path.open

            def opened(self, *a, **k):
                if self.name == target and after_first_iteration():
                    raise full
                return real_open(self, *a, **k)
            monkeypatch.setattr(Path, "open", opened)
        else:
            method = "write_bytes" if where == "state" else "write_text"

            def write(self, data, *a, **k):
                if self.name == target and after_first_iteration():
                    real(self, data[: len(data) // 2], *a, **k)      # half of it, then the disk is full
                    raise full
                return real(self, data, *a, **k)
            monkeypatch.setattr(Path, method, write)
    else:
        from matplotlib.figure import Figure

        real_savefig = Figure.savefig

        def savefig(self, fname, *a, **k):
            if after_first_iteration() and "eval_return" in str(fname):
                Path(fname).write_bytes(b"half a png")
                raise full
            return real_savefig(self, fname, *a, **k)
        monkeypatch.setattr(Figure, "savefig", savefig)
    assert mbrl(run_args(out, 3)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "No space left on device (ENOSPC)" in err and "free some space" in err
    assert f"mbrl run --resume {out}" in err
    assert "the last verified checkpoint is " in err and "checkpoints/00000" in err
    named = {"buffer": "000001/buffer.npz", "state": "000001/state.pt", "run_info": "run_info.json",
             "metrics": "metrics.csv", "plot": "plots/eval_return.png"}[where]
    assert f"cannot write {out}" in err and named in err, err
    assert leftovers(out) == []
    assert run_folder.verify_checkpoint(out / "checkpoints" / "000000") is None   # the resume point is whole
    monkeypatch.undo()
    assert mbrl(["run", "--resume", str(out)]) == 0
    same_metrics(read_metrics(out / "metrics.csv"), uninterrupted[3])


def _mount_tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True, text=True)
    return done.returncode == 0


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
def test_a_run_on_a_full_tmpfs_stops_with_one_line_and_resumes_once_space_is_back(tmp_path, uninterrupted):
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "120k"):
        pytest.skip("mounting a tmpfs needs root (CI and the project's machines have it)")
    try:
        out = disk / "run"
        full = subprocess.run([sys.executable, "-m", "mbrl_lib.cli", *run_args(out, 3)], env=ENV,
                              capture_output=True, text=True, timeout=120)
        assert full.returncode == 2, full.stderr[-2000:]
        assert full.stderr.count("\n") == 1 and "(ENOSPC)" in full.stderr and f"--resume {out}" in full.stderr
        assert leftovers(out) == []
        subprocess.run(["mount", "-o", "remount,size=30m", str(disk)], check=True)
        resumed = subprocess.run([sys.executable, "-m", "mbrl_lib.cli", "run", "--resume", str(out)],
                                 env=ENV, capture_output=True, text=True, timeout=120)
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        same_metrics(read_metrics(out / "metrics.csv"), uninterrupted[3])
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


# ------------------------------------------------------------------------ signals
# Moments of the SIGTERM, after the run's first metrics row appears: drawn once, seeded.
SIGTERM_DELAYS = [round(float(d), 2) for d in np.random.default_rng(48).uniform(0.0, 2.0, size=2)]


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
@pytest.mark.parametrize("delay", SIGTERM_DELAYS)
def test_sigterm_stops_gracefully_and_the_resume_gives_the_same_run(delay, tmp_path, uninterrupted):
    out = tmp_path / "run"
    proc = start_slow(tmp_path, 0.7, run_args(out, 6))
    wait_for(lambda: rows_done(out) >= 1, what="iteration 0")
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err[-2000:]
    assert "stopped by SIGTERM" in err and f"mbrl run --resume {out}" in err and "Traceback" not in err
    segment = json.loads((out / "run_info.json").read_text())["segments"][-1]
    assert segment["stopped"] == "signal" and segment["signal"] == "SIGTERM"
    assert leftovers(out) == []
    resumed = subprocess.run([sys.executable, "-m", "mbrl_lib.cli", "run", "--resume", str(out)],
                             env=ENV, capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    same_metrics(read_metrics(out / "metrics.csv"), uninterrupted[6])


SIGNAL_IN_CHECKPOINT_DRIVER = textwrap.dedent('''
    import os, signal, sys
    from mbrl_lib.data.buffer import ReplayBuffer
    real = ReplayBuffer.save
    def save(self, path):
        if "000001" in str(path):
            os.kill(os.getpid(), signal.SIGTERM)   # arrives in the middle of the checkpoint's write
        return real(self, path)
    ReplayBuffer.save = save
    from mbrl_lib.cli import main
    sys.exit(main(sys.argv[1:]))
''')


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
def test_a_signal_during_a_checkpoint_write_waits_for_its_end(tmp_path, uninterrupted):
    from mbrl_lib.experiments.run_folder import verify_checkpoint

    driver = tmp_path / "driver.py"
    driver.write_text(SIGNAL_IN_CHECKPOINT_DRIVER)
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, str(driver), *run_args(out, 3)], env=ENV, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 143, done.stderr[-2000:]
    assert verify_checkpoint(out / "checkpoints" / "000001") is None      # written whole, then stopped
    assert leftovers(out) == []
    resumed = subprocess.run([sys.executable, "-m", "mbrl_lib.cli", "run", "--resume", str(out)],
                             env=ENV, capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    info = json.loads((out / "run_info.json").read_text())
    assert info["segments"][1]["resumed_from_checkpoint"] == "000001"
    same_metrics(read_metrics(out / "metrics.csv"), uninterrupted[3])


# -------------------------------------------------------------- time spent stopped
def test_the_clock_counts_a_gap_without_cpu_as_stopped_only():
    assert clock._count_gap(0.3, 0.0) == 0.0              # an ordinary tick
    assert clock._count_gap(10.0, 9.5) == 0.0             # a busy process that held the GIL
    assert clock._count_gap(10.0, 0.1) == pytest.approx(10.0 - 0.1 - clock.TICK)
    assert clock._count_gap(1.5, 0.0) == 0.0              # too short to tell


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
def test_time_spent_stopped_is_not_run_time(tmp_path):
    out = tmp_path / "run"
    proc = start_slow(tmp_path, 1.0, run_args(out, 4))
    wait_for(lambda: rows_done(out) >= 1, what="iteration 0")
    started = time.monotonic()
    proc.send_signal(signal.SIGSTOP)
    time.sleep(4.0)
    proc.send_signal(signal.SIGCONT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-2000:]
    outside = time.monotonic() - started
    segment = json.loads((out / "run_info.json").read_text())["segments"][0]
    assert 3.0 < segment["paused_seconds"] < 5.0
    rows = read_metrics(out / "metrics.csv")
    # the iterations after the stop took about 1 s each (the slowed evaluation), not 5
    assert max(r["iter_seconds"] for r in rows[1:]) < 3.5, [r["iter_seconds"] for r in rows]
    # the run's own clock: what it spent after iteration 0 is the parent's time less the stop
    assert rows[-1]["wall_seconds"] < rows[0]["wall_seconds"] + outside - 2.5


def test_a_run_folder_that_cannot_be_made_is_one_line_saying_the_run_did_not_start(tmp_path, capsys,
                                                                                   monkeypatch):
    # a folder the user may not write into (root may write anywhere, so the refusal is made here)
    out = tmp_path / "not_mine" / "run"
    real_mkdir = Path.mkdir

    def mkdir(self, *a, **k):
        if out.parent in (self, *self.parents):
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return real_mkdir(self, *a, **k)
    monkeypatch.setattr(Path, "mkdir", mkdir)
    assert mbrl(run_args(out, 3)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Permission denied (EACCES)" in err and "the run did not start" in err
    assert "give the same command again" in err and "--resume" not in err
