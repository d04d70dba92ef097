"""A faulty plant never takes the tool down silently; a third-party FMU swaps in through
[plant.map] (issue [master], RELIABILITY)."""

from __future__ import annotations

import textwrap

import pytest
from mcap.reader import make_reader

from cosim.cli import main

pytestmark = pytest.mark.slow

RENAMED_MAP = """
[plant.map]
x = "pos_east"
y = "pos_north"
z = "altitude"
vx = "vel_east"
vy = "vel_north"
vz = "vel_up"
heading = "yaw"
phase = "flight_phase"
vx_cmd = "cmd_ve"
vy_cmd = "cmd_vn"
brake_cmd = "cmd_brake"
wind_x = "gust_e"
wind_y = "gust_n"
wind_z = "gust_u"
x0 = "start_e"
y0 = "start_n"
z0 = "start_alt"
heading0 = "start_yaw"
seed = "rng_seed"
"""


def _scenario(tmp_path, fmu, extra="", params=""):
    path = tmp_path / "s.toml"
    path.write_text(
        textwrap.dedent(f"""\
        [run]
        step_s = 1.0
        end_s = 60.0
        [swarm]
        count = 3
        release_m = [200.0, 150.0, 400.0]
        spread_m = [150.0, 150.0, 60.0]
        [plant]
        fmu = "{fmu}"
        [plant.parameters]
        deploy_time = 2.0
        {params}
        """)
        + extra
    )
    return path


def _valid_log(path):
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages())
        assert n == summary.statistics.message_count
        # the last data sample (the failure itself is an /events message at the failure time)
        last = max(
            m.log_time
            for _, c, m in make_reader(path.open("rb")).iter_messages()
            if c.topic.endswith("/truth")
        )
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return last, meta


@pytest.mark.parametrize(("param", "status"), [("error_at_s", "Error"), ("fatal_at_s", "Fatal")])
def test_do_step_error_stops_the_run_with_a_finished_log(tmp_path, capsys, test_fmu, param, status):
    fmu = test_fmu("faulty")
    out = tmp_path / "f.mcap"
    code = main(["run", str(_scenario(tmp_path, fmu, params=f"{param} = 2.0")), "--out", str(out),
                 "--quiet"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 3
    assert "agent 0" in err and "at t = 2 s" in err and f"returned {status}" in err
    assert "injected fault at t = 2" in err  # the FMU's last log line
    last, meta = _valid_log(out)
    assert last == 2_000_000_000  # up to the step before the failure
    assert meta["cosim.log.recording"]["status"] == "aborted"


def test_nan_output_is_an_error_never_logged(tmp_path, capsys, test_fmu):
    fmu = test_fmu("faulty")
    out = tmp_path / "n.mcap"
    code = main(["run", str(_scenario(tmp_path, fmu, params="nan_at_s = 3.0")), "--out", str(out),
                 "--quiet"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 3
    assert "output x = nan is not finite" in err and "at t = 3 s" in err and "agent 0" in err
    last, _ = _valid_log(out)
    assert last == 2_000_000_000


def test_swap_through_plant_map(tmp_path, capsys, test_fmu):
    fmu = test_fmu("renamed")
    code = main(["run", str(_scenario(tmp_path, fmu, extra=RENAMED_MAP)), "--no-record", "--quiet",
                 "--metrics", str(tmp_path / "m.json")])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    # without the map: the missing contract names with the closest FMU names, exit 2
    code = main(["run", str(_scenario(tmp_path, fmu)), "--no-record", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert "missing output x" in err or "no command inputs" in err
    code = main(["inspect", str(fmu)])
    text = capsys.readouterr().out
    assert code == 2 and "does NOT fit" in text


def test_swap_reports_closest_names(tmp_path, capsys, test_fmu):
    fmu = test_fmu("renamed")
    partial = "\n".join(line for line in RENAMED_MAP.splitlines() if not line.startswith("z ="))
    code = main(["run", str(_scenario(tmp_path, fmu, extra=partial)), "--no-record", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert "missing output z" in err and "closest FMU variables" in err


def test_inspect_builtin_fits(capsys, test_fmu):
    from cosim.plant.build import ensure_fmu

    assert main(["inspect", str(ensure_fmu("unicycle"))]) == 0
    assert "fits the plant contract: kind unicycle" in capsys.readouterr().out
