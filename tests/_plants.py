"""Plants the physics tests build: a SAP plant with one crate welded where its config says."""

from __future__ import annotations

import numpy as np


def SapPlantWithCrate(crate, name: str = "crate"):
    """(builder, plant, parser, crate instance): a discrete SAP plant (2 ms, hydroelastic with
    fallback, as the scenarios) in a new DiagramBuilder, with the crate `crate` (a
    `sim.workcell.CrateConfig`) named `name` welded at its `xyz`; the plant not finalised."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    from hrc_planner.sim.workcell import MakeCrateSdf

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap",
                             contact_model="hydroelastic_with_fallback"), builder,
    )  # fmt: skip
    parser = Parser(plant)
    (instance,) = parser.AddModelsFromString(MakeCrateSdf(crate, name), "sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(name, instance),
                     RigidTransform(np.asarray(crate.xyz, float)))  # fmt: skip
    return builder, plant, parser, instance
