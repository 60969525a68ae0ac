"""What keeps the closed loop fast without changing its physics: no camera work nobody reads,
no state integrated for nothing, and the damage monitor's surface loads as the plain sums define
them."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from hrc_planner.control.contacts import SurfaceLoads
from hrc_planner.control.trials import BuildTrialDiagram, MakeTrialSchedule, SampleTrialMushrooms, TrialConfig
from hrc_planner.sim.scenario import LoadScenario
from hrc_planner.sim.station import AddCamera, MakeHrcStation


@pytest.fixture(scope="module")
def station():
    return MakeHrcStation(LoadScenario())


def test_no_camera_or_lcm_without_the_learned_detector(station):
    kinds = {type(s).__name__ for s in station.diagram.GetSystems()}
    assert "RgbdSensor" not in kinds and "LcmPublisherSystem" not in kinds
    assert station.scene_graph.RendererCount() == 0


def test_the_camera_stays_for_the_learned_detector_without_lcm():
    scenario = LoadScenario()
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.002)
    plant.Finalize()
    AddCamera(builder, scenario.camera)
    kinds = {type(s).__name__ for s in builder.GetSystems()}
    assert "RgbdSensor" in kinds and "LcmPublisherSystem" not in kinds
    builder.Build()


def test_nothing_is_integrated(station):
    # The plant is discrete and the feed-forward's model is held without state.
    context = station.diagram.CreateDefaultContext()
    assert context.num_continuous_states() == 0
    assert any(s.get_name() == "arm_feedforward_model" for s in station.diagram.GetSystems())


def test_surface_loads_are_the_plain_sums():
    config = TrialConfig(grip_force_n=12.0, grip_force_limit_n=20.0)
    spec = SampleTrialMushrooms(1, seed=3)[0]
    schedule = dc.replace(MakeTrialSchedule(config, spec), pull_distance=0.0, carry_distance=0.0, t_pull=2.0)
    diagram, parts = BuildTrialDiagram(config, spec, schedule)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.4)  # squeezing
    plant = parts["plant"]
    results = plant.get_contact_results_output_port().Eval(plant.GetMyContextFromRoot(simulator.get_context()))
    assert results.num_hydroelastic_contacts() >= 2
    for k in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(k)
        surface, F = info.contact_surface(), np.asarray(info.F_Ac_W().translational())
        n = sum(surface.area(f) * np.asarray(surface.face_normal(f)) for f in range(surface.num_faces()))
        field = surface.tri_e_MN() if surface.is_triangle() else surface.poly_e_MN()
        pressure = max(field.EvaluateAtVertex(v) for v in range(surface.num_vertices()))
        force, peak = SurfaceLoads(surface, F)
        assert force == pytest.approx(abs(F @ n) / np.linalg.norm(n), rel=1e-12)
        assert peak == pressure
