"""The run's accounting keys: margin violations, contact episodes, damage causes, on the JSON line."""

import json
from dataclasses import asdict

from hrc_planner.sim.run import RunMetrics, Simulate
from hrc_planner.sim.scenario import LoadScenario

NEW_KEYS = (
    "robot_static_contacts", "robot_static_peak_force_n", "nontarget_mushroom_contacts",
    "nontarget_mushroom_peak_force_n", "margin_violations", "protective_stops", "damage_causes",
    "peak_force_by_cause_n", "contact_episodes",
)  # fmt: skip


def test_new_keys_default_and_serialise():
    d = asdict(RunMetrics())
    assert all(k in d for k in NEW_KEYS)
    assert d["damage_causes"] == [] and d["margin_violations"] == 0 and d["protective_stops"] == 0
    json.dumps(d, allow_nan=False)


def test_every_step_below_d_stop_is_a_margin_violation():
    # With d_stop far beyond the operator's distance every 20 ms step violates the margin.
    scenario = LoadScenario(scenario_text="{planner: {d_safe: 3.0, d_stop: 2.5}}")
    metrics = Simulate(scenario, duration=0.2, progress=False)
    assert metrics.min_separation_m is not None and metrics.min_separation_m < 2.5
    assert metrics.margin_violations == 10
    d = asdict(metrics)
    assert len(d["damage_causes"]) == 14 and all(c == [] for c in d["damage_causes"])
    assert set(d["peak_force_by_cause_n"]) == {"grip", "collision", "landing", "pile"}
    json.dumps(d, allow_nan=False)


def test_logged_contact_episodes_are_named_by_their_bodies():
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import SpatialInertia

    from hrc_planner.sim.run import _NamedEpisodes

    plant = MultibodyPlant(0.0)
    hand = plant.AddRigidBody("panda_hand", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    board = plant.AddRigidBody("board_0", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.Finalize()
    named = _NamedEpisodes(plant, [(1.23456, int(hand.index()), ("static", int(board.index())), 6.7641)])
    assert named == [{"t": 1.235, "robot_body": "panda_hand", "other": "static", "other_body": "board_0",
                      "force_n": 6.764}]  # fmt: skip
    json.dumps(named)
