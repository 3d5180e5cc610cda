"""docs/extending.md's worked example runs: a user's controller simulated, swept and tuned."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).parents[1] / "docs" / "examples" / "pid_feedforward.py"


@pytest.mark.slow  # about a minute: a sweep and three tuner steps at tiny sizes
def test_the_worked_example_simulates_sweeps_and_tunes_its_own_parameters(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode in (0, 3), proc.stderr[-3000:]  # 3: it fell back to the start
    assert "simulate: paper scenario" in proc.stdout and "diverged False" in proc.stdout
    assert proc.stdout.count("DIVERGED") == 0 and "sweep: slip amplitude" in proc.stdout
    assert "[gradient] it   3" in proc.stdout and "kp1=" in proc.stdout
    gains = json.loads((tmp_path / "gains.json").read_text())
    assert sorted(gains) == ["kd", "ki", "kp"] and len(gains["kp"]) == 2
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["controller"] == "PIDFeedforward()"
    assert result["rollouts"]["controller"]["type"] == "PIDFeedforward"
