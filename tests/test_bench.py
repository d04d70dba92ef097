"""Every benchmark script starts (its --help), so a moved module cannot silently break one;
the figures themselves are printed by the scripts, never asserted (noisy machines)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("script", sorted(p.name for p in (ROOT / "bench").glob("*.py")))
def test_benchmark_script_starts(script: str) -> None:
    done = subprocess.run([sys.executable, str(ROOT / "bench" / script), "--help"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "usage" in done.stdout.lower()


def _landing_safety():
    import importlib.util

    spec = importlib.util.spec_from_file_location("landing_safety", ROOT / "bench" / "landing_safety.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_landing_safety_bound_is_clopper_pearson() -> None:
    """No failure in N runs: the one-sided 95 % bound is 1 - 0.05^(1/N), about 3/N."""
    ls = _landing_safety()
    assert ls.upper_bound(0, 100) == pytest.approx(1 - 0.05 ** (1 / 100), rel=1e-9)
    assert ls.upper_bound(0, 100) < 0.03 < ls.upper_bound(1, 100)
    assert ls.upper_bound(5, 5) == 1.0


def test_the_landing_safety_campaign_runs_and_reports(capsys) -> None:
    ls = _landing_safety()
    assert ls.main(["--runs", "1", "--scenarios", "paper_linear_9", "--conditions", "mean3",
                    "--workers", "1", "--set", "run.end_s=20"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("paper_linear_9"))
    assert row.split()[1] == "mean3" and row.split()[-1] == "0"  # condition, no failed run
    # a mean wind of 3 m/s from a direction drawn from the seed
    (key,) = ls.overrides("mean3", 5)
    wind = eval(key.split("=", 1)[1])  # noqa: S307 - our own literal
    assert math.hypot(wind[0], wind[1]) == pytest.approx(3.0) and wind[2] == 0.0
