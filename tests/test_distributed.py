"""Two processes started with `jax.distributed` on localhost (gloo CPU collectives), one
CPU device each, give the sweep and the tuner's gradient of one process with two devices,
bit for bit (`experiments.distributed`); and its command line refuses bad mixes of modes."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import exit_status, python_env

from experiments import distributed

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT = 480.0  # s for both runs together; each took about 60 s on the project's 2 cores


def _start(tmp_path: Path, name: str, *options: str) -> tuple[subprocess.Popen, Path]:
    """`python -m experiments.distributed --out <name>.npz *options` in its own process
    group, its output to <name>.log; returns the process and the .npz path."""
    out, log = tmp_path / f"{name}.npz", (tmp_path / f"{name}.log").open("w")
    command = [sys.executable, "-m", "experiments.distributed", "--out", str(out), *options]
    env, output = python_env(), {"stdout": log, "stderr": subprocess.STDOUT}
    process = subprocess.Popen(command, cwd=ROOT, env=env, start_new_session=True, **output)
    log.close()
    return process, out


def _finish(process: subprocess.Popen, out: Path, deadline: float) -> dict:
    """The results of a started run, once it has exited with 0 by time.monotonic() = deadline;
    on a timeout its whole process group (the launcher's workers too) is killed."""
    log = out.with_suffix(".log")
    try:
        status = process.wait(timeout=max(1.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        pytest.fail(f"{out.stem} timed out; its output:\n{log.read_text()[-4000:]}")
    assert status == 0, f"{out.stem} exited with {status}; its output:\n{log.read_text()[-4000:]}"
    with np.load(out) as results:
        return dict(results)


@pytest.mark.slow
def test_two_processes_equal_one(tmp_path):
    deadline = time.monotonic() + TIMEOUT
    runs = {
        "two_processes": _start(tmp_path, "two", "--launch", "2", "--timeout", str(TIMEOUT - 30)),
        "one_process": _start(tmp_path, "one", "--single", "--devices-per-process", "2"),
    }
    two, one = (_finish(*run, deadline) for run in runs.values())
    assert (int(two.pop("processes")), int(one.pop("processes"))) == (2, 1)
    assert int(two["devices"]) == int(one["devices"]) == 2
    assert sorted(two) == sorted(one)
    assert one["sweep_loss"].shape == (8,) and one["gradient"].shape == (8,)
    assert np.all(np.isfinite(one["gradient"])) and np.all(one["gradient"] != 0)
    for name in one:
        np.testing.assert_array_equal(two[name], one[name], err_msg=name)


@pytest.mark.parametrize(
    "options",
    [
        ["--launch", "0"],
        ["--launch", "2", "--process-id", "0"],
        ["--single", "--coordinator", "localhost:1234"],
        ["--single", "--launch", "2"],
    ],
)
def test_usage_errors(options, tmp_path):
    assert exit_status(distributed.main, ["--out", str(tmp_path / "r.npz"), *options]) == 2
