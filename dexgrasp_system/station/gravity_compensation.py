"""Gravity compensation as a Drake system: u = -B^T tau_g(q).

Simulation-only stand-in for what the Franka's and the Allegro's own controllers do on hardware.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector

from dexgrasp_system.drake_release import ReleasableLeafSystem


class GravityCompensation(ReleasableLeafSystem):
    """Input ``state``: the plant's full state. Output ``actuation``: all plant actuators."""

    def __init__(self, plant):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._B = plant.MakeActuationMatrix()  # (nv, nu), unit columns for simple joint actuators
        self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self.DeclareVectorOutputPort("actuation", BasicVector(plant.num_actuators()), self._calc)

    def _calc(self, context, output):
        self._plant.SetPositionsAndVelocities(self._context, self.get_input_port(0).Eval(context))
        tau_g = self._plant.CalcGravityGeneralizedForces(self._context)
        output.SetFromVector(-self._B.T @ np.asarray(tau_g))
