"""After fmi2Fatal no call goes to any instance of that FMU (RELIABILITY "A faulty plant never
takes the tool down silently"): FaultyChute with fatal_at_s = 2 on agent 0 of 3."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.plant.contract import KIND_INPUTS, OUTPUTS, WIND_INPUTS
from cosim.plant.fmu import FmuFile, PlantArray, PlantError

INPUTS = list(KIND_INPUTS["linear"]) + list(WIND_INPUTS)


@pytest.fixture
def fatal_array(test_fmu):
    """(file, array, calls): 3 FaultyChute instances, agent 0 returns fmi2Fatal in the step
    from t = 2 s; ``calls`` records every FMI function that reaches the shared library."""
    f = FmuFile(test_fmu("faulty"))
    params = [{"x0": 100.0 * i, "y0": 0.0, "z0": 400.0, "seed": i + 1} for i in range(3)]
    params[0]["fatal_at_s"] = 2.0
    array = PlantArray(f, list(OUTPUTS), INPUTS, params)
    calls: list[tuple[int, str]] = []
    for inst in array.instances:
        # every FMI 2 function of FMPy's FMU2Slave goes through slave._call(name, *args)
        real = inst.slave._call

        def recording(fname, *args, _real=real, _agent=inst.agent):
            calls.append((_agent, fname))
            return _real(fname, *args)

        inst.slave._call = recording
    yield f, array, calls
    array.close()
    f.close()


def _step(array, t):
    array.write(np.zeros((3, len(INPUTS))))
    array.step(t, 1.0)
    return array.read()


def test_after_fatal_no_call_reaches_any_instance(fatal_array):
    f, array, calls = fatal_array
    instances = list(array.instances)
    _step(array, 0.0)
    _step(array, 1.0)
    assert {a for a, _ in calls} == {0, 1, 2}  # the recorder sees the calls
    assert (0, "fmi2DoStep") in calls and (2, "fmi2GetReal") in calls
    with pytest.raises(PlantError) as info:
        _step(array, 2.0)
    err = info.value
    assert err.fatal and err.status == 4
    assert err.agent == 0 and err.function == "DoStep" and err.time_s == 2.0
    assert "returned Fatal" in str(err) and "injected fault at t = 2" in err.last_log
    assert f.fatal
    assert calls[-1] == (0, "fmi2DoStep")  # agents 1 and 2 were not stepped after agent 0 failed
    logs = [list(inst.log) for inst in instances]
    calls.clear()

    for action in (lambda: array.step(3.0, 1.0), array.read,
                   lambda: array.write(np.zeros((3, len(INPUTS))))):  # fmt: skip
        with pytest.raises(
            PlantError, match="not called: an earlier call to this FMU returned Fatal"
        ):
            action()
    for inst in instances:  # nor through the instances one by one
        with pytest.raises(PlantError, match="not called"):
            inst.do_step(3.0, 1.0)
        with pytest.raises(PlantError, match="not called"):
            inst.get_by_name(["x"])
    array.close()  # no fmi2Terminate, no fmi2FreeInstance
    assert array.instances == []
    assert calls == []
    assert [list(inst.log) for inst in instances] == logs  # the FMU logged nothing new


def test_no_new_instance_after_fatal(fatal_array, monkeypatch):
    """A Fatal status corrupts every instance of the FMU: not even a new one is instantiated."""
    import fmpy.fmi2

    f, array, _ = fatal_array
    _step(array, 0.0)
    _step(array, 1.0)
    with pytest.raises(PlantError):
        _step(array, 2.0)
    instantiated = []
    real = fmpy.fmi2.FMU2Slave.instantiate

    def spy(self, *args, **kwargs):
        instantiated.append(self.instanceName)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(fmpy.fmi2.FMU2Slave, "instantiate", spy)
    with pytest.raises(PlantError, match="returned Fatal"):
        PlantArray(f, list(OUTPUTS), INPUTS, [{"x0": 0.0, "y0": 0.0, "z0": 400.0}])
    assert instantiated == []
