"""Scenario errors stop the run before any FMU loads: exit 2, key path, value, what is valid,
no traceback (RELIABILITY "Bad input is rejected early and clearly")."""

from __future__ import annotations

import textwrap

import pytest

from cosim.cli import main
from cosim.plant import fmu
from cosim.scenario import ScenarioError, load_scenario


@pytest.fixture(autouse=True)
def no_fmu_may_load(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("an FMU was loaded before the scenario was validated")

    monkeypatch.setattr(fmu.FmuFile, "__init__", refuse)


def _write(tmp_path, body: str):
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(body))
    return path


CASES = [
    ("[run]\nstep_s = 1.0\n[swarm]\ncuont = 3\n", "swarm.cuont: unknown key (did you mean swarm.count?)"),
    ("[run]\nstep_s = 1.0\n[sensors.gsp]\nsigma_m = 1\n", "sensors.gsp: unknown key (did you mean sensors.gps?)"),
    ('[run]\nstep_s = 1.0\n[swarm]\ncount = "three"\n', "swarm.count = 'three': Input should be a valid integer"),
    ("[run]\nstep_s = 1.0\n[swarm]\ncount = 2.5\n", "swarm.count = 2.5"),
    ("[run]\nstep_s = nan\n", "run.step_s = nan: must be a finite number"),
    ("[run]\nstep_s = 1.0\n[wind]\nsigma_mps = inf\n", "wind.sigma_mps = inf: must be a finite number"),
    ("[run]\nstep_s = 1.0\n[swarm]\ncount = 0\n", "swarm.count = 0: Input should be greater than or equal to 1"),
    ("[run]\nstep_s = 1.0\n[sensors.gps]\nprobability = 1.5\n", "sensors.gps.probability = 1.5: Input should be less than or equal to 1"),
    ("[run]\nstep_s = 1.0\n[sensors.gps]\nperiod_s = 2.5\n", "sensors.gps.period_s = 2.5: not an integer multiple of run.step_s = 1.0"),
    ("[run]\nstep_s = 0.5\n[[events]]\nat_s = 1.25\nkind = \"gps_outage\"\n", "events.0.at_s = 1.25: not an integer multiple"),
    ('[run]\nstep_s = 1.0\n[plant]\nfmu = "nowhere.fmu"\n', "plant.fmu = 'nowhere.fmu': no such file"),
    ("[swarm]\ncount = 3\n", "run: required key is missing"),
    ("[run]\nstep_s = 1.0\n[[events]]\nat_s = 2\nkind = \"gust\"\nvalues = [1.0]\n", "a gust needs values"),
    ('[run]\nstep_s = 1.0\n[plant]\nmodel = "glider"\n', "plant.model = 'glider'"),
    ('[run]\nstep_s = 1.0\n[plant]\nmodel = "parafoil"\n', 'plant.model = "parafoil" is steered by its brakes: set onboard.adapter = "parafoil-brakes"'),
    ('[run]\nstep_s = 1.0\n[onboard]\nadapter = "parafoil-brakes"\n', 'onboard.adapter = "parafoil-brakes" is for a plant steered by its brakes, not plant.model = "unicycle"'),
    ("[run]\nstep_s = 1.0\n[[events]]\nat_s = 2\nkind = \"gps_outage\"\nagents = [9]\n[swarm]\ncount = 3\n", "agents [9] do not exist"),
    ("[run\nstep_s = 1.0\n", "not valid TOML"),
    ('[run]\nstep_s = 1.0\n[guidance]\nmode = "IK"\n', "guidance.mode = 'IK'"),
    ("[run]\nstep_s = 1.0\n[guidance]\nstate_weight = [[1.0, 2.0], [3.0, 4.0]]\n", "the matrix must be symmetric"),
    ("[run]\nstep_s = 1.0\n[guidance]\ninput_weight = [[1.0, 2.0], [2.0, 1.0]]\n", "the matrix must be positive definite"),
    ("[run]\nstep_s = 1.0\n[guidance]\nstate_weight = -1.0\n", "guidance.state_weight: -1.0 is not a positive number"),
    ("[run]\nstep_s = 1.0\n[guidance]\ndamping = 0\n", "guidance.damping = 0"),
    ("[run]\nstep_s = 1.0\n[guidance]\npostural_wieght = 1\n", "did you mean guidance.postural_weight?"),
    ("[run]\nstep_s = 1.0\n[guidance]\nik_max_iterations = 0\n", "guidance.ik_max_iterations = 0"),
]  # fmt: skip


@pytest.mark.parametrize(("body", "message"), CASES)
@pytest.mark.parametrize("command", ["run", "validate"])
def test_bad_scenario_exits_2_with_the_key_path(tmp_path, capsys, body, message, command):
    path = _write(tmp_path, body)
    code = main([command, str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert "Traceback" not in err


def test_missing_scenario_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "none.toml")]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def test_set_overrides_any_key(tmp_path):
    path = _write(tmp_path, "[run]\nstep_s = 1.0\n")
    s = load_scenario(path, ["swarm.count=20", "plant.model=linear", "wind.mean_mps=[1, 2, 0]",
                             "sensors.gps.probability=0.5"])  # fmt: skip
    assert s.swarm.count == 20 and s.plant.model == "linear"
    assert s.wind.mean_mps == [1.0, 2.0, 0.0] and s.sensors.gps.probability == 0.5
    with pytest.raises(ScenarioError, match="swarm.count = 'x'"):
        load_scenario(path, ["swarm.count=x"])
    with pytest.raises(ScenarioError, match="expected key.path=value"):
        load_scenario(path, ["swarm.count"])


def test_defaults_reproduce_the_report(tmp_path):
    s = load_scenario(_write(tmp_path, "[run]\n"))
    assert s.run.step_s == 1.0
    assert s.swarm.release_m == [500.0, 500.0, 1000.0] and s.swarm.target_m == [0.0, 0.0]
    assert s.sensors.gps.sigma_m == pytest.approx(5 / 3)
    assert s.sensors.relative.sigma_m == pytest.approx(1 / 3)
    assert s.sensors.relative.range_m == 50 and s.network.range_m == 50
    assert s.wind.sigma_mps == 1.0 and s.wind.tau_s == 0.0
    assert s.avoidance.body_radius_m == 5 and s.avoidance.body_height_m == 10
    # the plant's constants are not scenario keys: the onboard model takes them from the FMU
    assert all(getattr(s.onboard, k) is None for k in ("sink_open_mps", "v_max_mps"))


def test_validate_ok(tmp_path, capsys):
    # --no-fmu: the scenario file alone (validate opening the FMU: tests/cosim/test_plant_swap.py)
    assert main(["validate", "--no-fmu", "scenarios/quick.toml"]) == 0
    assert "ok (3 agents" in capsys.readouterr().out


def test_a_scenario_error_crosses_processes_whole():
    """A sweep's worker sends its errors back pickled: the problems stay lines, not characters."""
    import pickle

    from cosim.scenario import ScenarioError

    err = ScenarioError(["onboard.x: unknown key", "run.end_s: must be > 0"], "a.toml")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is ScenarioError and back.problems == err.problems
    assert back.source == "a.toml" and str(back) == str(err)
