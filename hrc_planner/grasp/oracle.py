"""The oracle grasp source: grasp candidates from the mushrooms' true poses (a baseline)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from hrc_planner.grasp.types import GraspCandidate


class OracleGraspSource(LeafSystem):
    """Grasps on each mushroom's upper-middle stipe, from the plant's body poses.

    Input port `body_poses`: the plant's `body_poses` output (list of RigidTransform).
    Output ports: `grasp_candidates` (list[GraspCandidate], several approach angles per
    mushroom, best first) and `mushroom_caps` ([N, 4] cap centre and radius in world).

    Args:
        mushrooms: the placed `MushroomSpec`s (their frame M is the body frame).
        body_indices: each mushroom's body index in the plant.
        grip_fraction: where along the visible stipe to grip (0 bag .. 1 gills).
        opening_margin: jaw opening beyond the stipe diameter [m].
        approach_angles: about the stipe axis [rad], best first; 0 approaches from below,
            +-pi/2 from the sides.
        workspace: [N] bool, the mushrooms the robot works on (default: all); candidates are
            reported for these only.
    """

    def __init__(self, mushrooms, body_indices, *, grip_fraction=0.62, opening_margin=0.012,
                 approach_angles=(0.0, -0.785, 0.785, -1.571, 1.571, -2.356, 2.356),
                 workspace=None):  # fmt: skip
        super().__init__()
        self.workspace = np.ones(len(mushrooms), bool) if workspace is None else np.asarray(workspace, bool)
        self.mushrooms = list(mushrooms)
        self.body_indices = [int(b) for b in body_indices]
        # Grasp frames and cap centres expressed in each mushroom's frame M.
        self._X_MG = []
        for spec in self.mushrooms:
            X_WM_inv = spec.X_WM().inverse()
            self._X_MG.append([X_WM_inv @ spec.X_WG(grip_fraction, a) for a in approach_angles])
        self._p_MCap = [spec.X_WM().inverse().multiply(spec.p_WCap) for spec in self.mushrooms]
        self._openings = [s.stipe_diameter + opening_margin for s in self.mushrooms]
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort("grasp_candidates", lambda: AbstractValue.Make([]), self._CalcGrasps)
        self.DeclareAbstractOutputPort(
            "mushroom_caps", lambda: AbstractValue.Make(np.zeros((0, 4))), self._CalcCaps
        )
        self.DeclareAbstractOutputPort("mushroom_tops", lambda: AbstractValue.Make(np.zeros(0)), self._CalcTops)

    def _CalcGrasps(self, context, output):
        poses = self._poses.Eval(context)
        out = []
        for i, (b, X_MGs) in enumerate(zip(self.body_indices, self._X_MG)):
            if not self.workspace[i]:
                continue
            X_WM = poses[b]
            for k, X_MG in enumerate(X_MGs):
                out.append(GraspCandidate(X_WM @ X_MG, self._openings[i], 1.0 - 0.1 * k, i))
        output.set_value(out)

    def _CalcCaps(self, context, output):
        poses = self._poses.Eval(context)
        caps = np.array([
            np.concatenate([poses[b].multiply(p), [0.5 * s.cap_diameter]])
            for b, p, s in zip(self.body_indices, self._p_MCap, self.mushrooms)
        ]).reshape(-1, 4)  # fmt: skip
        output.set_value(caps)

    def _CalcTops(self, context, output):
        poses = self._poses.Eval(context)
        output.set_value(np.array([
            s.TopHeight(poses[b].rotation().matrix(), poses[b].translation())
            for b, s in zip(self.body_indices, self.mushrooms)
        ]))  # fmt: skip
