"""The certificate's command line: the report it writes, where the certificate holds and
where it does not, and its usage errors."""

import json
import subprocess
import sys

import pytest

import wmrjax as w
from experiments import certify


def test_cli_quick_writes_a_certificate(tmp_path):
    report = certify.main(
        ["--quick", "--peak-torque", "1e-3", "--out", str(tmp_path), "--no-compile-cache"]
    )
    with open(tmp_path / "certificate.json") as f:
        saved = json.load(f)
    for key in ("distribution", "spec", "n", "violations", "violating", "worst"):
        assert key in saved
    assert saved["p_violation_bound"] == 1.0 and not saved["holds"]
    assert saved["n"] == 8 and saved["violations"]["peak_torque"] == 8
    assert [v["index"] for v in saved["violating"]] == list(range(8))
    assert saved["distribution"]["ranges"]["long_amp"] == list(w.SampleRanges().long_amp)
    assert {"compile", "run", "total"} <= set(saved["wall_time_s"])
    assert saved["backend"] == report["backend"] and saved["device_count"] >= 1


def test_cli_where_the_certificate_holds(tmp_path):
    # a generous spec and a loose certificate: ε = 0.5, β = 0.1 need N ≥ ln(10)/0.5 = 4.6
    flags = ["--quick", "--epsilon", "0.5", "--beta", "0.1", "--max-error", "10"]
    command = [sys.executable, "-m", "experiments.certify", *flags]
    proc = subprocess.run(
        [*command, "--out", str(tmp_path), "--no-compile-cache", "--quiet"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(tmp_path / "certificate.json") as f:
        saved = json.load(f)
    assert saved["n"] == 8 and saved["n_required"] == 5
    assert saved["violations"] == {"any": 0, "diverged": 0, "max_error": 0, "peak_torque": 0}
    assert saved["violating"] == []
    assert saved["p_violation_bound"] == pytest.approx(1 - 0.1 ** (1 / 8), rel=1e-9)
    assert saved["holds"] and saved["bound_at_most_epsilon"]
    assert saved["confidence"] == pytest.approx(0.9)
    assert saved["spec"]["max_error_m"] == 10.0 and saved["spec"]["settle_s"] == 1.0
    worst = saved["worst"]
    assert 0 < worst["max_error_m"]["value"] <= 10.0
    assert 0 < worst["peak_torque_Nm"]["value"] <= saved["spec"]["peak_torque_Nm"]
    assert worst["first_divergence_s"] is None
    assert "(N ≥ 5, no violation): holds" in proc.stdout
    assert "violations: 0 (diverged 0, max error 0, peak torque 0)" in proc.stdout


@pytest.mark.parametrize(
    "flags",
    [
        ["--epsilon", "0"],
        ["--beta", "1"],
        ["--n", "0"],
        ["--max-error", "-1"],
        ["--peak-torque", "nan"],
        ["--widen", "0.5"],
        ["--settle", "20"],
        ["--controller", "nonesuch"],
    ],
)
def test_bad_flags_are_usage_errors(flags, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        certify.main([*flags, "--out", str(tmp_path), "--no-compile-cache"])
    assert exit_info.value.code == 2
