"""Loading our robot models into a Drake MultibodyPlant, and mapping joints by name.

Drake orders q, v and actuators by its own tree traversal, not by joint name; every exchange with
the rest of the project goes through the name-ordered helpers here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import LoadModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, ModelInstanceIndex, PdControllerGains

from dexgrasp_system import paths

PANDA_JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))


@dataclass(frozen=True)
class RobotInstances:
    panda: ModelInstanceIndex
    mount: ModelInstanceIndex
    allegro: ModelInstanceIndex
    table: ModelInstanceIndex


def make_parser(plant: MultibodyPlant) -> Parser:
    """A Parser that resolves ``package://franka_allegro/...``."""
    parser = Parser(plant)
    pm = parser.package_map()
    if not pm.Contains("franka_allegro"):
        pm.AddPackageXml(str(paths.require_file(paths.MODELS_PACKAGE_XML, "models package.xml")))
    return parser


def add_robot(plant: MultibodyPlant, directives: str | Path = paths.ROBOT_DIRECTIVES) -> RobotInstances:
    """Adds table + Panda + mount + Allegro from the model directives. Call before Finalize()."""
    parser = make_parser(plant)
    ProcessModelDirectives(LoadModelDirectives(str(paths.require_file(directives, "robot directives"))),
                           plant, parser)
    get = plant.GetModelInstanceByName
    return RobotInstances(get("panda"), get("allegro_mount"), get("allegro"), get("table"))


def add_hand(plant: MultibodyPlant, X_WH: RigidTransform | None = None, name: str = "allegro") -> ModelInstanceIndex:
    """Adds the hand-only model. Welded at X_WH if given, else its root ``hand_root`` is free."""
    parser = make_parser(plant)
    parser.SetAutoRenaming(True)
    (instance,) = parser.AddModels(str(paths.require_file(paths.ALLEGRO_URDF, "Allegro URDF")))
    if name != plant.GetModelInstanceName(instance):
        plant.RenameModelInstance(instance, name)
    if X_WH is not None:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("hand_root", instance), X_WH)
    return instance


def joint_velocity_limits(names, directives: str | Path = paths.ROBOT_DIRECTIVES) -> np.ndarray:
    """The named joints' velocity limits (rad/s), as the robot's URDFs give them, read from the plant."""
    plant = MultibodyPlant(0.0)
    add_robot(plant, directives)
    plant.Finalize()
    return np.array([plant.GetJointByName(n).velocity_upper_limits()[0] for n in names])


def load_gains(path: str | Path = paths.DEFAULT_GAINS) -> dict[str, dict[str, tuple[float, float]]]:
    """Reads a controllers/*.yaml file: {model: {joint name: (kp, kd)}}."""
    path = paths.require_file(path, "controller gains file")
    raw = yaml.safe_load(path.read_text())
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for model, table in raw.items():
        if not isinstance(table, dict) or set(table) != {"kp", "kd"}:
            raise ValueError(f"'{path}': entry '{model}' must have exactly the keys kp and kd")
        if set(table["kp"]) != set(table["kd"]):
            raise ValueError(f"'{path}': '{model}' kp and kd name different joints")
        out[model] = {}
        for joint, kp in table["kp"].items():
            kd = table["kd"][joint]
            if not (float(kp) > 0 and float(kd) >= 0):
                raise ValueError(f"'{path}': {model}.{joint} needs kp > 0 and kd >= 0, got {kp=}, {kd=}")
            out[model][joint] = (float(kp), float(kd))
    return out


def _actuators(plant: MultibodyPlant, instance: ModelInstanceIndex) -> list[JointActuatorIndex]:
    """The instance's actuators in JointActuatorIndex order (works before and after Finalize)."""
    found = [JointActuatorIndex(i) for i in range(plant.num_actuators())]
    return [a for a in found if plant.get_joint_actuator(a).model_instance() == instance]


def apply_pd_gains(plant: MultibodyPlant, instance: ModelInstanceIndex, gains: dict[str, tuple[float, float]]) -> None:
    """Makes every actuator of ``instance`` a PD-controlled actuator. Call before Finalize()."""
    actuated = {plant.get_joint_actuator(a).joint().name(): a for a in _actuators(plant, instance)}
    if set(actuated) != set(gains):
        raise ValueError(f"gains for model '{plant.GetModelInstanceName(instance)}' name joints "
                         f"{sorted(set(gains) ^ set(actuated))} that are missing on one side")
    for joint, (kp, kd) in gains.items():
        plant.get_joint_actuator(actuated[joint]).set_controller_gains(PdControllerGains(p=kp, d=kd))


def position_indices(plant: MultibodyPlant, names) -> np.ndarray:
    """Indices into the plant's full q of the named single-dof joints, in the given order."""
    return np.array([plant.GetJointByName(n).position_start() for n in names])


def instance_state_selector(plant: MultibodyPlant, instance: ModelInstanceIndex, names) -> np.ndarray:
    """S (2n, 2n) with x_named = S @ x_instance for the instance's state output [q; v]."""
    joints = plant.GetJointIndices(instance)
    q_order = sorted((plant.get_joint(j).position_start(), plant.get_joint(j).name()) for j in joints
                     if plant.get_joint(j).num_positions() == 1)
    local = {name: k for k, (_, name) in enumerate(q_order)}
    n = len(names)
    if len(local) != n:
        raise ValueError(f"instance has {len(local)} single-dof joints, names lists {n}")
    S = np.zeros((2 * n, 2 * n))
    for i, name in enumerate(names):
        S[i, local[name]] = 1
        S[n + i, n + local[name]] = 1
    return S


def desired_state_selector(plant: MultibodyPlant, instance: ModelInstanceIndex, names) -> np.ndarray:
    """D (2n, n) with x_desired (actuator order, [q; v]) = D @ q_named, zero desired velocity."""
    order = [plant.get_joint_actuator(a).joint().name() for a in _actuators(plant, instance)]
    n = len(names)
    D = np.zeros((2 * n, n))
    for k, name in enumerate(order):
        D[k, list(names).index(name)] = 1
    return D
