"""The default workcell's layout: the simulated operator keeps clear of the robot's fixed links.

The robot can move away from the operator except with its pedestal and shoulder (links 0-1 turn
about a fixed vertical axis: they stay where they are); the operator's walking range must keep
the body at ISO 13854's arm gap (120 mm) from them, or no planner could keep `d_stop`. A minute
of the default operator's own motion, without physics or robot, checked against those links."""

import numpy as np
import pytest

pytest.importorskip("pydrake")


def test_the_default_operator_keeps_the_arm_gap_from_the_robot_fixed_links():
    from hrc_planner.planning.robot_model import SphereCapsuleDistances
    from hrc_planner.sim.scenario import LoadScenario
    from hrc_planner.sim.station import MakeHrcStation

    sc = LoadScenario()
    st = MakeHrcStation(sc)
    model = st.planner.core.model
    operator = st.operator
    fixed = [i for i, n in enumerate(model.spheres.body_names) if n in ("panda_link0", "panda_link1")]
    assert fixed
    # Links 0-1 stay where they are whatever the arm does (link 1 turns about its own axis).
    model.kinematics.SetArmPositions(model.plant_context, np.asarray(sc.robot.q_home, dtype=float))
    p_WS = model.kinematics.Calc(model.plant_context)[0][fixed]
    r_S = model.spheres.radius[fixed]
    available = np.ones(len(st.workcell.mushrooms), dtype=bool)
    worst = np.inf
    for t in np.arange(0.0, 60.0, 0.04):
        for e in operator.update(t, available):
            if e.kind == "grip":
                available[e.mushroom_id] = False
        a, b, r = st.body_model.segments(operator.pose(t))
        worst = min(worst, float(SphereCapsuleDistances(p_WS, r_S, a, b, r)[0].min()))
    assert worst >= 0.12, worst
