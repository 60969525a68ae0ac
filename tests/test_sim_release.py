"""What a run's Python systems hold is freed after the run (`sim.station.ReleasePythonSystems`)."""

from __future__ import annotations

import gc
import weakref

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, Gain

from hrc_planner.sim.station import ReleasePythonSystems, TrimHeap


class Payload:
    """Something big a system holds (weak-referenceable, so the test sees it go)."""

    def __init__(self):
        self.data = np.zeros(1000)


class Holder(LeafSystem):
    def __init__(self):
        super().__init__()
        self.payload = Payload()
        self.DeclareVectorInputPort("u", 1)
        self.DeclareVectorOutputPort("y", 1, self._Calc)

    def _Calc(self, context, output):
        output.SetAtIndex(0, self.get_input_port().Eval(context)[0] + self.payload.data.size)


def _Build():
    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource([1.0]))
    holder = builder.AddSystem(Holder())
    gain = builder.AddSystem(Gain(2.0, 1))
    builder.Connect(src.get_output_port(), holder.get_input_port())
    builder.Connect(holder.get_output_port(), gain.get_input_port())
    builder.ExportOutput(gain.get_output_port(), "y")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    assert diagram.GetOutputPort("y").Eval(context)[0] == 2.0 * 1001.0
    return diagram, weakref.ref(holder.payload), weakref.ref(diagram)


def test_a_python_system_keeps_what_it_holds_until_released():
    diagram, payload, _ = _Build()
    del diagram
    gc.collect()
    # The Drake issue the release works around: the system and what it holds outlive the diagram.
    assert payload() is not None

    diagram, payload, diagram_ref = _Build()
    assert ReleasePythonSystems(diagram) == 1  # the Holder; Drake's own systems are left whole
    del diagram
    gc.collect()
    assert payload() is None
    assert diagram_ref() is None  # the builder's reference cycle no longer keeps the diagram


def test_simulate_releases_its_station(monkeypatch):
    from hrc_planner.sim import run as R
    from hrc_planner.sim.scenario import LoadScenario, SeedScenario

    released = []
    real = R.ReleasePythonSystems
    monkeypatch.setattr(R, "ReleasePythonSystems", lambda d: released.append(real(d)))
    metrics = R.Simulate(SeedScenario(LoadScenario(), 0), duration=0.1, progress=False)
    assert metrics.complete and len(released) == 1 and released[0] >= 5


def test_the_heap_is_trimmed_where_the_c_library_can():
    import ctypes.util
    import sys

    trimmed = TrimHeap()
    assert isinstance(trimmed, bool)
    name = ctypes.util.find_library("c")
    if sys.platform.startswith("linux") and name and hasattr(ctypes.CDLL(name), "malloc_trim"):
        assert trimmed  # glibc
