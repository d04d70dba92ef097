"""What a new user meets first (issue [first-contact]): the progress bar, the build message,
errors named by their source, ``~`` in paths, a status row that matches the exit code, a full
``cosim summary``, the scenario comments, the LICENSE and a README that stands alone."""

from __future__ import annotations

import io
import json
import re
import shutil
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest

from cosim.cli import EXIT_COLLISION, EXIT_PLANT_FAILURE, main, run_outcome
from cosim.log.progress import ProgressObserver, fraction_done
from cosim.master import run
from cosim.plant import build
from cosim.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "scenarios" / "quick.toml"
S = 1_000_000_000


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


# ---------------------------------------------------------------- progress


def test_fraction_done_is_the_larger_of_descent_and_time() -> None:
    assert fraction_done(400.0, 100.0, 10 * S, 400 * S) == pytest.approx(0.75)  # by altitude
    assert fraction_done(400.0, 390.0, 200 * S, 400 * S) == pytest.approx(0.5)  # by time
    assert fraction_done(400.0, 0.0, 1 * S, 400 * S) == 1.0  # everyone on the ground
    assert fraction_done(400.0, 420.0, 0, 400 * S) == 0.0  # lifted above the start: not < 0
    assert fraction_done(0.0, 0.0, 0, 400 * S) == 0.0  # released on the ground


@pytest.mark.slow
def test_progress_bar_shows_landed_and_mean_altitude_and_ends_at_100_percent() -> None:
    stream = Terminal()
    s = load_scenario(QUICK)
    result = run(s, observers=[ProgressObserver(stream)], record=False)
    text = stream.getvalue()
    assert result.status == "ok" and result.metrics["landed"] == 3
    assert "landed 0/3" in text and "landed 3/3" in text
    assert re.search(r"mean altitude \d+ m", text)
    percents = [int(p) for p in re.findall(r"(\d+)%\|", text)]
    assert percents == sorted(percents) and percents[-1] == 100
    # the run ends long before end_s (400 s): the bar still reaches 100 % on the landing
    assert result.metrics["sim_s"] < 0.5 * s.run.end_s
    assert text.rstrip().endswith(f"t = {result.metrics['sim_s']:.0f} s: ok, landed 3/3")


@pytest.mark.slow
def test_progress_lines_off_a_terminal_climb_by_tenths_to_the_landing() -> None:
    stream = io.StringIO()
    result = run(load_scenario(QUICK), observers=[ProgressObserver(stream)], record=False)
    lines = stream.getvalue().splitlines()
    percents = [int(m.group(1)) for line in lines if (m := re.search(r"\((\d+) %\)", line))]
    assert percents == sorted(percents) and percents[-1] == 100 and len(percents) >= 5
    assert all("mean altitude" in line for line in lines[:-1])
    assert lines[-1] == f"t = {result.metrics['sim_s']:.0f} s: ok, landed 3/3"


def test_a_run_that_fails_before_its_first_step_prints_the_reason_alone(tmp_path, capsys):
    bad = tmp_path / "corrupt.fmu"
    bad.write_bytes(b"PK\x03\x04 not really a zip archive")
    scenario = tmp_path / "s.toml"
    scenario.write_text('[run]\nend_s = 10.0\n[plant]\nfmu = "corrupt.fmu"\n')
    code = main(["run", str(scenario), "--no-record", "--set", "swarm.count=2"])
    err = capsys.readouterr().err
    assert code == 2
    assert "corrupt.fmu" in err and "invalid FMU" in err
    assert "t = 0 s" not in err  # no progress line before the reason


# ---------------------------------------------------------------- the build message


def test_first_run_says_it_builds_the_plant(monkeypatch, capsys, tmp_path) -> None:
    built = []
    monkeypatch.setattr(build, "is_stale", lambda model, *a, **k: model not in built)
    monkeypatch.setattr(build, "ensure_fmu", lambda model, *a, **k: built.append(model))
    from cosim.cli import _build_plant

    _build_plant(load_scenario(QUICK), quiet=False)
    err = capsys.readouterr().err
    assert built == ["unicycle"]
    assert "building the unicycle plant FMU UnicycleChute.fmu" in err
    _build_plant(load_scenario(QUICK), quiet=False)  # up to date now: silent
    assert capsys.readouterr().err == "" and built == ["unicycle"]


def test_a_failed_build_is_a_plant_failure(monkeypatch, capsys) -> None:
    def fail(model, *a, **k):
        raise build.BuildError("no C compiler on the PATH")

    monkeypatch.setattr(build, "is_stale", lambda *a, **k: True)
    monkeypatch.setattr(build, "ensure_fmu", fail)
    assert main(["run", str(QUICK), "--no-record", "--quiet"]) == EXIT_PLANT_FAILURE
    assert "no C compiler on the PATH" in capsys.readouterr().err


# ---------------------------------------------------------------- errors by their source


def test_a_bad_set_is_named_as_the_command_line_s(capsys) -> None:
    assert main(["validate", str(QUICK), "--set", "swarm.count=abc"]) == 2
    err = capsys.readouterr().err
    assert "swarm.count = 'abc'" in err and "(from --set swarm.count=abc)" in err


def test_problems_of_the_file_are_not_blamed_on_a_set(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[run]\nend_s = 10.0\n[swarm]\ncount = 0\n")
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path, ["swarm.target_m=[1, 2]", "run.seed=-1"])
    problems = caught.value.problems
    assert any(p.startswith("swarm.count") and "--set" not in p for p in problems)
    assert any(p.startswith("run.seed") and p.endswith("(from --set run.seed=-1)")
               for p in problems)  # fmt: skip


# ---------------------------------------------------------------- ~ in paths


def test_tilde_is_expanded_in_every_path(monkeypatch, tmp_path, capsys) -> None:
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    shutil.copy(build.ensure_fmu("linear"), home / "Mine.fmu")
    shutil.copy(QUICK, home / "quick.toml")
    s = load_scenario("~/quick.toml", ["plant.fmu=~/Mine.fmu", "record.path=~/a.mcap"])
    assert s.fmu_file() == home / "Mine.fmu"
    assert s.log_path() == home / "a.mcap"
    code = main(["run", "~/quick.toml", "--set", "plant.fmu=~/Mine.fmu", "--set", "run.end_s=20",
                 "--out", "~/b.mcap", "--metrics", "~/m.json", "--quiet"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert (home / "b.mcap").is_file() and (home / "m.json").is_file()


# ---------------------------------------------------------------- status and exit code


def _result(status: str, collisions: int) -> SimpleNamespace:
    return SimpleNamespace(status=status, metrics={"collisions": collisions},
                           collided=collisions > 0)  # fmt: skip


@pytest.mark.parametrize(
    ("status", "collisions", "flag", "shown", "code"),
    [("ok", 0, True, "ok", 0), ("ok", 2, False, "ok", 0),
     ("ok", 2, True, f"collision (2; exit {EXIT_COLLISION})", EXIT_COLLISION),
     ("plant_failure", 0, True, "plant failure (exit 3)", 3),
     ("interrupted", 1, True, "interrupted (exit 130)", 130)],
)  # fmt: skip
def test_status_row_and_exit_code_are_decided_together(status, collisions, flag, shown, code):
    assert run_outcome(_result(status, collisions), flag) == (shown, code)


@pytest.mark.slow
def test_a_collision_with_fail_on_collision_says_so_in_the_summary(tmp_path, capsys) -> None:
    metrics = tmp_path / "m.json"
    code = main(["run", "scenarios/crossing_13.toml", "--set", "avoidance.enabled=false",
                 "--no-record", "--fail-on-collision", "--metrics", str(metrics)])  # fmt: skip
    out = capsys.readouterr().out
    m = json.loads(metrics.read_text())
    assert m["collisions"] > 0 and code == EXIT_COLLISION == m["exit_code"]
    status_row = next(line for line in out.splitlines() if line.strip().startswith("status"))
    assert f"exit {EXIT_COLLISION}" in status_row and "collision" in status_row


# ---------------------------------------------------------------- cosim summary


@pytest.mark.slow
def test_summary_lists_per_agent_topics_and_the_final_figures(tmp_path, capsys) -> None:
    log, metrics = tmp_path / "q.mcap", tmp_path / "q.json"
    assert main(["run", str(QUICK), "--out", str(log), "--metrics", str(metrics),
                 "--quiet"]) == 0  # fmt: skip
    m = json.loads(metrics.read_text())
    capsys.readouterr()
    assert main(["summary", str(log)]) == 0
    text = capsys.readouterr().out
    for signal in ("truth", "command", "gps", "estimate", "beliefs", "avoidance", "guidance"):
        assert re.search(rf"^\s+{signal}\s+3\s+\d+\s+\d+\s+[\d.]+ %$", text, re.M), signal
    assert re.search(r"^\s+/swarm/metrics\s+\d+\s+\d+\s+[\d.]+ %$", text, re.M)
    shares = [float(x) for x in re.findall(r"([\d.]+) %$", text, re.M)]
    assert sum(shares) == pytest.approx(100.0, abs=0.5)  # every topic's bytes, once
    assert "MB on disk" in text
    assert re.search(rf"centroid_error_m\s+{m['centroid_error_m']:.2f} m", text)
    assert re.search(rf"rms_to_target_m\s+{m['rms_to_target_m']:.2f} m", text)
    assert re.search(rf"min_separation_m\s+{m['min_separation_m']:.2f} m", text)
    assert re.search(rf"landed\s+{m['landed']}$", text, re.M)
    assert "recording complete" in text and "UnicycleChute.fmu" in text


@pytest.mark.parametrize(
    ("content", "message"),
    [(None, "no such file"), (b"", "empty file"), (b"hello, not a log", "not an MCAP file"),
     (b"\x89MCAP0\r\n" + b"\x00" * 40, "not a readable MCAP")],
)  # fmt: skip
def test_summary_of_a_bad_file_is_a_message_not_a_traceback(tmp_path, capsys, content, message):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    assert main(["summary", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_summary_of_a_partial_log_says_it_is_unfinished(tmp_path, capsys) -> None:
    path = tmp_path / "run.mcap.partial"
    path.write_bytes(b"\x89MCAP0\r\n")
    assert main(["summary", str(path)]) == 2
    assert "unfinished log" in capsys.readouterr().err


# ---------------------------------------------------------------- files a user reads


def test_quick_scenario_runs_the_whole_chain_as_its_comment_says() -> None:
    s = load_scenario(QUICK)
    assert s.guidance.mode == "ik" and s.localization.enabled and s.avoidance.enabled
    assert s.wind.sigma_mps > 0 and s.sensors.gps.sigma_m > 0
    comment = "".join(line for line in QUICK.read_text().splitlines(True) if line[0] == "#")
    assert "whole onboard chain" in comment and "direct" not in comment


def test_license_file_matches_the_package_metadata() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License\n")


def test_readme_stands_alone() -> None:
    """No link or path outside the repository; every linked or quoted repository file exists."""
    text = (ROOT / "README.md").read_text()
    assert "../" not in text and "shared/" not in text
    assert not re.search(r"DESIGN|RELIABILITY|STYLE\.md", text)
    assert "Localization, collision avoidance, and centroid navigation of parachutes swarm" in text
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        assert target.startswith("http") or (ROOT / target).exists(), target
    for path in re.findall(r"`((?:plant|scenarios|bench|cosim|controllers|tests)/[\w./-]+)`",
                           text):  # fmt: skip
        if "<" not in path and "build/" not in path:
            assert (ROOT / path).exists(), path
