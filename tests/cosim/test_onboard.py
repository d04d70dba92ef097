"""The onboard model and the wiring (cosim/onboard.py, issue [wiring]): one source for every
plant constant the onboard software uses, from the FMU's own parameters, from [onboard], or
identified by a probe of a third-party FMU."""

from __future__ import annotations

import ast
import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

import controllers.guidance
from controllers.signals import DirectInputs
from controllers.voronoi import agent_cell
from cosim.cli import main
from cosim.log import recording
from cosim.master import Master, run
from cosim.onboard import build_blocks, fmu_parameters, onboard_model
from cosim.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "scenarios" / "quick.toml"


def _sink(mass=100.0, g=9.81, rho=1.225, cd=1.5, area=45.0) -> float:
    """The open sink rate of the plant's readme: m g = ½ ρ Cd A v²."""
    return math.sqrt(2 * mass * g / (rho * cd * area))


def _blocks(*overrides: str):
    """The model and blocks a run of quick.toml would build (the plant's parameters read from
    the built FMU's model description, as a run does)."""
    from cosim.plant.build import ensure_fmu
    from cosim.plant.fmu import FmuFile

    s = load_scenario(QUICK, list(overrides))
    with FmuFile(ensure_fmu(s.plant.model)) as f:
        report = onboard_model(s, s.plant.model, fmu_parameters(f.variables, s))
    truth = np.zeros((3, 8))
    truth[:, 0] = [0.0, 100.0, 200.0]
    truth[:, 2] = 300.0
    return report, build_blocks(s, report.model, truth)


def test_the_builtin_model_comes_from_the_fmu_parameters() -> None:
    report, _ = _blocks()
    m = report.model
    assert m.sink_open_mps == pytest.approx(_sink(), rel=1e-12)
    assert m.sink_min_mps == pytest.approx(0.25 * _sink(), rel=1e-12)
    assert abs(m.sink_open_mps - 4.87) < 0.005  # the report's 4.87 m/s
    assert m.v_max_mps == 13.0 and m.omega_max_radps == pytest.approx(math.pi / 6, rel=1e-15)
    assert report.source["sink_open_mps"] == "fmu parameters"
    assert report.warnings == []


def test_the_plant_s_minimum_speed_reaches_the_low_level() -> None:
    """plant.parameters.v_min (the unicycle FMU cannot fly slower) is the onboard v_min_mps
    the avoidance's unicycle law honours; 0 by default."""
    report, b = _blocks()
    assert report.model.v_min_mps == 0.0
    report, b = _blocks("plant.parameters.v_min=4.0")
    assert report.model.v_min_mps == 4.0 and report.source["v_min_mps"] == "fmu parameters"
    assert b.avoidance.cfg.model.v_min_mps == 4.0


def test_area_open_moves_the_sink_rate_of_every_block() -> None:
    report, b = _blocks("plant.parameters.area_open=30.0", "lowlevel.brake_altitude_m=500")
    v = _sink(area=30.0)
    assert report.model.sink_open_mps == pytest.approx(v, rel=1e-12)
    assert b.localization.cfg.selfloc.sink.v_open == pytest.approx(v, rel=1e-12)  # the filter
    assert b.guidance.cfg.model.sink_open_mps == pytest.approx(v, rel=1e-12)  # time to ground
    assert b.avoidance.cfg.sink_open_mps == pytest.approx(v, rel=1e-12)  # low level, eq. 9
    assert b.avoidance.cfg.cell.vertical_reach_m == pytest.approx(v * 1.0, rel=1e-12)  # (21)
    # the direct baseline's landing brake (below brake_altitude_m) takes the sink to its minimum
    cmd = b.direct.step(0.0, DirectInputs(np.array([[0.0, 0.0, 300.0]]), np.zeros(1))).commands
    assert cmd[0, 2] == pytest.approx(0.75 * v, rel=1e-12)


def test_kappa_reaches_the_cells_the_landed_rule_and_the_ellipses(tmp_path, monkeypatch):
    # the cells: a neighbour 30 m away with σ = 2 m shrinks the cell by κσ
    for kappa in (2.0, 3.0):
        _, b = _blocks(f"avoidance.kappa={kappa}")
        assert b.avoidance.cfg.cell.kappa == kappa == b.guidance.cfg.model.kappa
    areas = {}
    for kappa in (2.0, 3.0):
        _, b = _blocks(f"avoidance.kappa={kappa}")
        mean = np.array([[0.0, 0.0, 300.0], [30.0, 0.0, 300.0]])
        cov = np.stack([np.eye(3) * 4.0] * 2)
        cell = agent_cell(0, mean, cov, np.ones(2, bool), b.avoidance.cfg.cell)
        areas[kappa] = cell.polygon.area
    assert areas[2.0] > areas[3.0]
    # the believed-landed rule of the guidance, and the ellipses drawn in the log
    seen: dict[str, set[float]] = {"landed": set(), "ellipses": set()}
    landed, rings = controllers.guidance.believed_landed, recording.ellipse_rings

    def spy_landed(z, cov, altitude_m, kappa=None):
        seen["landed"].add(kappa)
        return landed(z, cov, altitude_m, kappa)

    def spy_rings(centers, covs, kappa, n_points=32):
        seen["ellipses"].add(kappa)
        return rings(centers, covs, kappa, n_points)

    monkeypatch.setattr(controllers.guidance, "believed_landed", spy_landed)
    monkeypatch.setattr(recording, "ellipse_rings", spy_rings)
    s = load_scenario(QUICK, ["avoidance.kappa=2", "run.end_s=30", "record.writer=inline"])
    assert run(s, log_path=tmp_path / "k.mcap").status == "ok"
    assert seen == {"landed": {2.0}, "ellipses": {2.0}}


def test_the_wind_s_pushes_come_from_the_model_to_the_cells_and_the_guidance() -> None:
    """The one-step push and the landed keep-out's push over the response time: from the
    onboard model's wind (σ and τ of [wind], or [onboard]), the same in the cells and in the
    guidance's landed clearance; none with avoidance.wind_margin = false."""
    _, b = _blocks("wind.sigma_mps=3.0", "wind.tau_s=2.0")
    m = b.model
    assert (m.wind_sigma_mps, m.wind_tau_s) == (3.0, 2.0)
    cell = b.avoidance.cfg.cell
    assert cell.wind_push_m == pytest.approx(m.kappa * 3.0 * 1.0)
    assert cell.landed_push_m == pytest.approx(m.landed_push_m(1.0))
    assert cell.landed_push_m > cell.wind_push_m * math.sqrt(7.0)  # a correlated gust drifts on
    assert b.guidance.cfg.landed_push_m == cell.landed_push_m
    _, b = _blocks("wind.sigma_mps=3.0", "onboard.wind_tau_s=0.0")
    assert b.avoidance.cfg.cell.landed_push_m == pytest.approx(9.0 * math.sqrt(7.0))
    _, b = _blocks("wind.sigma_mps=3.0", "avoidance.wind_margin=false")
    assert b.avoidance.cfg.cell.landed_push_m == 0.0 == b.guidance.cfg.landed_push_m


def test_the_landing_plan_is_made_from_the_release_and_spaced_by_the_keep_out() -> None:
    """[guidance] landing = "slots": one slot per agent, summing to zero, spaced by default
    by the guidance's clearance round a landed canopy plus two body radii; the agent released
    farthest east gets the easternmost slot. None without it (the report's guidance)."""
    _, b = _blocks()
    assert b.guidance.cfg.slots == ()
    _, b = _blocks("guidance.landing=slots", "wind.sigma_mps=3.0")
    g = b.guidance.cfg
    slots = np.array(g.slots)
    assert slots.shape == (3, 2)
    np.testing.assert_allclose(slots.sum(axis=0), 0.0, atol=1e-9)
    spacing = g.landed_clearance_m + g.landed_push_m + 2 * b.model.body_radius_m
    d = np.linalg.norm(slots[:, None] - slots[None], axis=2)
    np.testing.assert_allclose(d[np.triu_indices(3, 1)], spacing, rtol=1e-12)  # a triangle
    assert int(np.argmax(slots[:, 0])) == 2  # released at x = 200 m, the easternmost
    _, b = _blocks("guidance.landing=slots", "guidance.slot_spacing_m=80.0")
    d = np.linalg.norm(np.diff(np.array(b.guidance.cfg.slots), axis=0), axis=1)
    np.testing.assert_allclose(d, 80.0, rtol=1e-12)
    # an agent that cannot stop: two loiter circles' diameters more (v_min from the plant)
    _, b = _blocks("guidance.landing=slots", "plant.parameters.v_min=4.0")
    g, m = b.guidance.cfg, b.model
    assert m.v_min_mps == 4.0
    loiter = 4.0 / m.omega_max_radps
    d = np.linalg.norm(np.diff(np.array(g.slots), axis=0), axis=1)
    np.testing.assert_allclose(d, g.landed_clearance_m + g.landed_push_m + 2 * m.body_radius_m
                               + 4 * loiter, rtol=1e-12)  # fmt: skip


def test_no_plant_constant_is_written_outside_the_onboard_model() -> None:
    """The sink rates (4.87, 4.871, 1.218, 1.22) and κ's 3 appear in no product module but the
    onboard model's defaults (controllers/model.py)."""
    sink = re.compile(r"(?<![\d.])(4\.87\d*|1\.218|1\.22)(?!\d)")
    kappa = re.compile(r"kappa[^=\n]*[=:][^=\n]*?(?<![\d.])3(\.0)?(?![\d.])")
    found = []
    for folder in ("cosim", "controllers", "bench"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name == "model.py" and folder == "controllers":
                continue
            text = path.read_text()
            prose = set()  # docstrings quote the report's values: not code
            for node in ast.walk(ast.parse(text)):
                if (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                        and isinstance(node.value.value, str)):  # fmt: skip
                    prose.update(range(node.lineno, node.end_lineno + 1))
            for number, line in enumerate(text.splitlines(), 1):
                code = line.split("#", 1)[0]
                if number not in prose and (sink.search(code) or kappa.search(code)):
                    found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert found == []


def test_a_declared_value_far_from_the_plant_s_warns_unless_allowed(capsys) -> None:
    report, _ = _blocks("onboard.sink_open_mps=6.0")
    assert report.model.sink_open_mps == 6.0 and report.source["sink_open_mps"] == "[onboard]"
    (warning,) = report.warnings
    assert "onboard.sink_open_mps = 6 differs from the plant's 4.87113" in warning
    assert _blocks("onboard.sink_open_mps=6.0", 'onboard.mismatch="allow"')[0].warnings == []
    assert _blocks("onboard.sink_open_mps=4.9")[0].warnings == []  # within 10 %
    assert main(["validate", str(QUICK), "--set", "onboard.sink_open_mps=6.0"]) == 0
    assert "warning: onboard.sink_open_mps = 6 differs" in capsys.readouterr().out


def test_a_moved_lowlevel_key_says_where_it_went() -> None:
    with pytest.raises(ScenarioError, match=r"lowlevel.sink_open_mps: moved to onboard.sink_"):
        load_scenario(QUICK, ["lowlevel.sink_open_mps=5.0"])


def _sluggish(tmp_path: Path, test_fmu, onboard: str, extra: str = "") -> Path:
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(f"""\
        [run]
        end_s = 600.0
        [swarm]
        count = 5
        release_m = [300.0, 300.0, 600.0]
        spread_m = [300.0, 300.0, 200.0]
        [plant]
        fmu = "{test_fmu("sluggish")}"
        [plant.parameters]
        deploy_time = 7.0
        [onboard]
        {onboard}
        """) + extra)  # fmt: skip
    return path


#: SluggishChute's truth (tests/fmus/sluggish/readme.md)
SLUGGISH = {"sink_open_mps": _sink(area=34.048313202832155), "v_min_mps": 4.0, "response_s": 1.5}


def test_a_third_party_plant_without_onboard_model_is_flown_with_a_warning(tmp_path, test_fmu):
    s = load_scenario(_sluggish(tmp_path, test_fmu, ""), ["run.end_s=5", "record.enabled=false"])
    result = run(s)
    assert any("declare it in [onboard] or set onboard.identify = true" in w
               for w in result.warnings)  # fmt: skip


@pytest.mark.slow
def test_identify_measures_a_third_party_plant_and_it_lands(tmp_path, test_fmu) -> None:
    assert SLUGGISH["sink_open_mps"] == pytest.approx(5.6, rel=1e-12)
    path = _sluggish(tmp_path, test_fmu, "identify = true")
    log = tmp_path / "slug.mcap"
    s = load_scenario(path, ["record.writer=inline"])
    master = Master(s, [recording.LogObserver(log, writer="inline")])
    result = master.run()
    found = master.model_report.identified
    assert found["sink_open_mps"] == pytest.approx(5.6, rel=0.02)
    assert found["v_min_mps"] == pytest.approx(4.0, rel=0.1)
    assert found["response_s"] == pytest.approx(1.5, abs=0.3)
    assert master.model.sink_open_mps == found["sink_open_mps"]
    assert result.status == "ok" and result.metrics["landed"] == 5
    assert result.metrics["collisions"] == 0
    with log.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert float(meta["cosim.onboard"]["identified.sink_open_mps"]) == found["sink_open_mps"]
    assert "(identified)" in meta["cosim.onboard"]["sink_open_mps"]


@pytest.mark.slow
def test_identified_localization_is_as_good_as_the_true_model(tmp_path, test_fmu) -> None:
    """GPS available 30 % of the time: the filter predicts with the onboard model most steps,
    so a wrong sink rate shows. Identified, its self-localization RMSE is within 1.1 x that of
    the same runs with SluggishChute's true values declared (5 seeds pooled)."""
    truth = ", ".join(f"{k} = {v!r}" for k, v in SLUGGISH.items())
    cases = {"identified": "identify = true", "declared": truth + ", sink_min_mps = " +
             repr(0.25 * SLUGGISH["sink_open_mps"])}  # fmt: skip
    rmse = {}
    for name, onboard in cases.items():
        squares = []
        for seed in range(1, 6):
            s = load_scenario(_sluggish(tmp_path, test_fmu, onboard.replace(", ", "\n")),
                              ["sensors.gps.probability=0.3", f"run.seed={seed}",
                               "record.enabled=false"])  # fmt: skip
            m = run(s).metrics
            assert m["landed"] == 5
            squares.append(m["self_loc_rmse_m"] ** 2)
        rmse[name] = math.sqrt(np.mean(squares))
    assert rmse["identified"] <= 1.1 * rmse["declared"], rmse
