"""The object's disturbance and damping, as an ExternallyAppliedSpatialForce source.

Simulation only. Input ``force_W`` (3,) is set per trial phase by the trial runner; damping
(-m c_lin v, -I c_ang w) acts at all times, like Isaac Gym's per-body velocity decay.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem


class ObjectDisturbance(LeafSystem):
    def __init__(self, plant, body, mass_kg: float, inertia_B: np.ndarray, linear_damping: float,
                 angular_damping: float):
        super().__init__()
        self._body_index = body.index()
        self._mass = float(mass_kg)
        self._I_B = np.asarray(inertia_B, dtype=float)
        self._c_lin, self._c_ang = float(linear_damping), float(angular_damping)
        self._poses = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self._vels = self.DeclareAbstractInputPort(
            "body_spatial_velocities", plant.get_body_spatial_velocities_output_port().Allocate())
        self._force = self.DeclareVectorInputPort("force_W", 3)
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc)

    def _calc(self, context, output):
        X_WB = self._poses.Eval(context)[int(self._body_index)]
        V_WB = self._vels.Eval(context)[int(self._body_index)]
        R_WB = X_WB.rotation().matrix()
        I_W = R_WB @ self._I_B @ R_WB.T
        f_W = np.asarray(self._force.Eval(context)) - self._mass * self._c_lin * V_WB.translational()
        tau_W = -self._c_ang * I_W @ V_WB.rotational()
        F = ExternallyAppliedSpatialForce()
        F.body_index = self._body_index
        F.p_BoBq_B = np.zeros(3)  # frame M's origin is the centre of mass
        F.F_Bq_W = SpatialForce(tau=tau_W, f=f_W)
        output.set_value([F])
