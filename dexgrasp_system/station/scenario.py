"""The typed schema of a station scenario YAML (loaded with Drake's ``yaml_load_typed``).

Every config class has ``validate(where)``, which raises ScenarioError naming the field path
(``object.mass``) and the allowed range. It runs however a config is made: the constructor and
``dataclasses.replace`` (through ``__post_init__``) and ``load_scenario``, which also checks every YAML
value's type against the schema before Drake fills the dataclasses, and names the file.
"""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.


import dataclasses as dc
import functools
import math
import types
import typing
from pathlib import Path

import yaml
from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_load_typed

from dexgrasp_system import paths
from dexgrasp_system.perception.noise import DepthNoise


class ScenarioError(ValueError):
    """A scenario value outside its allowed range or of the wrong type; the message names the field."""


def _finite(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _check(ok: bool, where: str, field: str, value, allowed: str) -> None:
    if not ok:
        raise ScenarioError(f"{where}{field}={value!r}: {allowed}")


def _vector(where: str, field: str, value, n: int, what: str = "finite numbers") -> None:
    _check(isinstance(value, list | tuple) and len(value) == n and all(_finite(v) for v in value), where, field,
           value, f"must be {n} {what}")


@dc.dataclass
class CameraConfig:
    name: str = "camera0"
    p_WC: list[float] = dc.field(default_factory=lambda: [1.25, -0.55, 0.75])  # camera position, m
    p_WT: list[float] = dc.field(default_factory=lambda: [0.55, 0.0, 0.05])  # point it looks at, m

    def __post_init__(self):
        self.validate()

    def validate(self, where: str = "camera.") -> None:
        _vector(where, "p_WC", self.p_WC, 3, "finite numbers (metres)")
        _vector(where, "p_WT", self.p_WT, 3, "finite numbers (metres)")
        _check(math.dist(self.p_WC, self.p_WT) > 0.05, where, "p_WT", self.p_WT,
               "must be at least 0.05 m from p_WC (the camera looks at it)")


@dc.dataclass
class ViewerConfig:
    """Where a person watches a trial from: the Meshcat replay's camera and the filmstrip camera (a
    simulation-only colour camera, ``sim_only.viewer_image``). Both look at the object's place on the
    table raised by ``target_height_m``, so the object and the hand fill the view, not the room."""

    offset_m: list[float] = dc.field(default_factory=lambda: [0.7, -0.6, 0.15])  # camera minus target, in W, m
    target_height_m: float = 0.25  # the target: the object's (x, y) on the table, this high, m
    width: int = 480  # filmstrip frame size, pixels
    height: int = 360
    fov_y_deg: float = 60.0  # filmstrip camera's vertical field of view, degrees

    def __post_init__(self):
        self.validate()

    def validate(self, where: str = "viewer.") -> None:
        _vector(where, "offset_m", self.offset_m, 3)
        _check(sum(v * v for v in self.offset_m) > 0.01, where, "offset_m", self.offset_m,
               "must be at least 0.1 m from the target")
        _check(_finite(self.target_height_m), where, "target_height_m", self.target_height_m, "must be finite (m)")
        for name in ("width", "height"):
            v = getattr(self, name)
            _check(isinstance(v, int) and 16 <= v <= 4096, where, name, v, "must be an integer in [16, 4096] pixels")
        _check(_finite(self.fov_y_deg) and 0 < self.fov_y_deg < 180, where, "fov_y_deg", self.fov_y_deg,
               "must be in (0, 180) degrees")

    def pose(self, p_WO_xy) -> tuple[list[float], list[float]]:
        """(p_WC, p_WT): the camera position and its target for an object at p_WO_xy (x, y) on the table."""
        p_WT = [float(p_WO_xy[0]), float(p_WO_xy[1]), self.target_height_m]
        return [t + d for t, d in zip(p_WT, self.offset_m, strict=True)], p_WT


@dc.dataclass
class CameraNoiseConfig:
    """Imperfections of the simulated camera (e.g. stations/sim_noisy.yaml); absent: a perfect camera.

    Depth noise: the fields named as in ``perception.noise.DepthNoise`` (range-dependent Gaussian noise,
    edge dropout, flying pixels) are applied to every rendered depth image, so ``camera0.depth_image``
    and ``camera0.point_cloud`` are both noisy. Each image's noise is drawn from
    np.random.default_rng((seed, round(t * 1e6))), so it is reproducible.

    Calibration error: ``calibration_error`` is X_CC', the pose of the *believed* camera frame C' in the
    true optical frame C. The camera renders from the true X_WC (look-at of ``camera.p_WC``, ``p_WT``);
    perception (the point cloud in W, segmentation, the observation frame O) uses X_WC' = X_WC * X_CC',
    as a real station uses its (slightly wrong) extrinsic calibration.
    """

    depth_noise: bool = True  # False: no depth noise (calibration error only)
    # DepthNoise's fields, flat so that the station YAML can set them; their defaults are DepthNoise's own.
    sigma_min_m: float = DepthNoise.sigma_min_m
    sigma_quadratic_m_per_m2: float = DepthNoise.sigma_quadratic_m_per_m2
    sigma_reference_depth_m: float = DepthNoise.sigma_reference_depth_m
    edge_jump_m: float = DepthNoise.edge_jump_m
    edge_dropout_prob: float = DepthNoise.edge_dropout_prob
    flying_pixel_prob: float = DepthNoise.flying_pixel_prob
    flying_pixel_max_behind_m: float = DepthNoise.flying_pixel_max_behind_m
    seed: int = 0
    calibration_error: Transform = dc.field(default_factory=Transform)  # X_CC'; identity: a perfect calibration

    def validate(self, where: str = "camera_noise.") -> None:
        try:
            self.depth_noise_model()
        except (TypeError, ValueError) as e:
            raise ScenarioError(f"{where}: {e}") from e

    def depth_noise_model(self):
        """The perception.noise.DepthNoise of these fields (validates them), or None when depth_noise is off."""
        if not self.depth_noise:
            return None
        return DepthNoise(**{f.name: getattr(self, f.name) for f in dc.fields(DepthNoise) if f.name != "enabled"})

    def X_CCbelieved(self):
        """X_CC' as a RigidTransform."""
        return self.calibration_error.GetDeterministicValue()


@dc.dataclass
class BoxObjectConfig:
    """The object on the table: a box of ``size`` and ``mass``, an object of the library by name, or a
    user's mesh file (``mesh_file``, imported with ``objects.import_mesh``; it wins over ``library``)."""

    library: str = ""  # an object name from `python -m dexgrasp_system.objects list` (empty: the box)
    mesh_file: str = ""  # an OBJ/STL/PLY file (empty: no user mesh); a relative path is from the working dir
    mesh_scale: float = 1.0  # converts the mesh file's units to metres (0.001 for millimetres)
    name: str = "box"
    size: list[float] = dc.field(default_factory=lambda: [0.06, 0.09, 0.16])  # extents, m
    mass: float = 0.4  # kg
    p_WO: list[float] = dc.field(default_factory=lambda: [0.55, 0.0])  # x, y on the table, m
    yaw_deg: float = 0.0  # rotation about W's z, degrees
    rgba: list[float] = dc.field(default_factory=lambda: [0.85, 0.55, 0.1, 1.0])

    def __post_init__(self):
        self.validate()

    def validate(self, where: str = "object.") -> None:
        _vector(where, "size", self.size, 3, "extents in metres")
        _check(all(0.005 <= v <= 1.0 for v in self.size), where, "size", self.size,
               "each extent must be in [0.005, 1.0] m")
        _check(_finite(self.mass) and 0.001 <= self.mass <= 20.0, where, "mass", self.mass,
               "must be in [0.001, 20] kg")
        _vector(where, "p_WO", self.p_WO, 2, "finite numbers (x, y on the table, m)")
        _check(_finite(self.yaw_deg), where, "yaw_deg", self.yaw_deg, "must be finite (degrees)")
        _check(_finite(self.mesh_scale) and self.mesh_scale > 0, where, "mesh_scale", self.mesh_scale,
               "must be a finite number > 0 (0.001 for millimetres)")
        _vector(where, "rgba", self.rgba, 4)
        _check(all(0 <= v <= 1 for v in self.rgba), where, "rgba", self.rgba, "each value must be in [0, 1]")


CAMERA_SOURCES = ("point_cloud", "depth_image", "pyk4a")  # HardwareConfig.camera_source
PYK4A_INTRINSICS = ("camera_model", "factory")  # HardwareConfig.pyk4a_intrinsics


@dc.dataclass
class HardwareConfig:
    """The real robot's LCM interface (dexgrasp_system/station/hardware_station.py).

    Its presence in a scenario makes `builder.make_station` build the hardware interface instead of
    the simulation. The emulator (station/emulator.py, simulation only) serves the same channels.
    """

    # The LCM bus. Only ever used outside tests: tests pass a `DrakeLcm("memq://")` in instead.
    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    panda_command_channel: str = "PANDA_COMMAND"  # lcmt_panda_command, position mode
    panda_status_channel: str = "PANDA_STATUS"  # lcmt_panda_status
    allegro_command_channel: str = "ALLEGRO_COMMAND"  # lcmt_allegro_command
    allegro_status_channel: str = "ALLEGRO_STATUS"  # lcmt_allegro_status
    # Where camera0.point_cloud comes from (one of CAMERA_SOURCES):
    #   "point_cloud"  lcmt_point_cloud on point_cloud_channel (a driver that sends clouds)
    #   "depth_image"  lcmt_image_array (Drake's camera-driver message) on depth_image_channel: the depth
    #                  image (16U mm or 32F m, raw, zlib or PNG) back-projected with the Azure Kinect model
    #   "pyk4a"        an Azure Kinect read directly in this process (station/azure_kinect.py; needs pyk4a)
    camera_source: str = "point_cloud"
    point_cloud_channel: str = "DRAKE_POINT_CLOUD_camera0"  # lcmt_point_cloud from the camera driver
    depth_image_channel: str = "DRAKE_RGBD_CAMERA_IMAGES_camera0"  # lcmt_image_array from the camera driver
    # camera_source "pyk4a" only: which device (k4a device index), how often it is read (s), how long a
    # capture may take (s), and the back-projection: "camera_model" (perception.camera.AZURE_KINECT_NFOV,
    # as for depth images) or "factory" (the device's own calibration, with lens distortion).
    pyk4a_device_id: int = 0
    pyk4a_period: float = 0.1
    pyk4a_timeout_s: float = 1.0
    pyk4a_intrinsics: str = "camera_model"
    # The Allegro driver's joint order in its messages, by our joint names (empty: joint_0..joint_15,
    # i.e. index, middle, ring, thumb; four joints each from the palm outwards).
    allegro_message_joint_names: list[str] = dc.field(default_factory=list)
    command_period: float = 0.005  # how often the station sends Panda and Allegro commands, s
    # X_WC: the calibrated camera pose; applied to clouds whose frame_name is not "world".
    X_WC: Transform = dc.field(default_factory=Transform)
    # Watchdog (station/watchdog.py): a Panda or Allegro status with no new message for longer than
    # status_timeout_s (status_startup_timeout_s before the first one) trips it: the arm holds its last
    # measured position and the trial aborts ("controller error: status stale (...)"). Checked every
    # watchdog_period. Seconds, on the trial diagram's clock (real time on the robot).
    status_timeout_s: float = 0.1
    status_startup_timeout_s: float = 2.0
    watchdog_period: float = 0.005
    # A camera cloud older than this (no new accepted message) is stale: the trial supervisor does not
    # judge from it (the camera judge's verdict becomes "controller error: camera: ..."). Seconds.
    camera_timeout_s: float = 0.5
    # Emulator only (simulation): how often it publishes robot status and camera messages, s. The
    # emulator publishes depth images (lcmt_image_array, 32F metres; zlib-compressed if
    # emulator_depth_image_zlib) when camera_source is "depth_image", else point clouds.
    emulator_status_period: float = 0.005
    emulator_camera_period: float = 0.1
    emulator_depth_image_zlib: bool = False

    def __post_init__(self):
        self.validate()

    def validate(self, where: str = "hardware.") -> None:
        _check(self.camera_source in CAMERA_SOURCES, where, "camera_source", self.camera_source,
               f"must be one of {CAMERA_SOURCES}")
        _check(self.pyk4a_intrinsics in PYK4A_INTRINSICS, where, "pyk4a_intrinsics", self.pyk4a_intrinsics,
               f"must be one of {PYK4A_INTRINSICS}")
        for name in ("command_period", "emulator_status_period", "emulator_camera_period", "status_timeout_s",
                     "status_startup_timeout_s", "watchdog_period", "camera_timeout_s", "pyk4a_period",
                     "pyk4a_timeout_s"):
            v = getattr(self, name)
            _check(_finite(v) and v > 0, where, name, v, "must be a finite number > 0 (seconds)")
        names = self.allegro_message_joint_names
        _check(not names or (len(names) == 16 and len(set(names)) == 16), where, "allegro_message_joint_names",
               names, "must name 16 distinct joints (or be empty)")

    @property
    def camera_channel(self) -> str | None:
        """The LCM channel the camera data arrives on (None for the direct pyk4a source)."""
        return {"point_cloud": self.point_cloud_channel, "depth_image": self.depth_image_channel}.get(
            self.camera_source)


HOME_POSE = paths.STATIONS_DIR / "home_pose.yaml"  # the one copy of the robot's home pose


def home_pose(name: str) -> list[float]:
    """``q_home_panda`` (7) or ``q_home_allegro`` (16) from stations/home_pose.yaml, radians (a fresh list)."""
    return list(_home_pose()[name])


@functools.lru_cache(maxsize=1)
def _home_pose() -> dict[str, tuple[float, ...]]:
    raw = yaml.safe_load(HOME_POSE.read_text())
    if not isinstance(raw, dict) or set(raw) != {"q_home_panda", "q_home_allegro"}:
        raise ScenarioError(f"{HOME_POSE}: must give exactly q_home_panda and q_home_allegro")
    for name, n in (("q_home_panda", 7), ("q_home_allegro", 16)):
        _vector(str(HOME_POSE) + ": ", name, raw[name], n, "finite joint angles (radians)")
    return {k: tuple(float(x) for x in v) for k, v in raw.items()}


@dc.dataclass
class Scenario:
    directives: str = str(paths.ROBOT_DIRECTIVES.relative_to(paths.REPO_DIR))  # repo-relative path
    gains: str = str(paths.DEFAULT_GAINS.relative_to(paths.REPO_DIR))  # controllers/*.yaml
    time_step: float = 0.001  # plant discrete step, s
    discrete_contact_approximation: str = "sap"
    contact_model: str = "point"
    # SAP's near-rigid threshold (Drake's beta, MultibodyPlantConfig): Drake's default 1.0 may soften stiff
    # contacts artificially (its docs), and the fingertips' light links make grasp contacts "stiff": with Drake's
    # default contact material a held metal_mug crept 1.3 cm out of the hand during the lift and fell; at 0 it
    # held. 0 turns that softening off.
    sap_near_rigid_threshold: float = 0.0
    # the grasp-trial protocol (sim/protocols/NAME.yaml) whose contact material the hand and the object get
    # (point stiffness, dissipation, friction; sim/contact.py): a grasp is simulated here as it was there.
    # None: Drake's defaults (it estimates them from the plant's masses and its penetration allowance).
    contact_protocol: str | None = "strict"
    # the home pose (rad): stations/home_pose.yaml's unless the station YAML sets its own
    q_home_panda: list[float] = dc.field(default_factory=lambda: home_pose("q_home_panda"))
    q_home_allegro: list[float] = dc.field(default_factory=lambda: home_pose("q_home_allegro"))
    camera: CameraConfig = dc.field(default_factory=CameraConfig)
    viewer: ViewerConfig = dc.field(default_factory=ViewerConfig)  # the replay's and the filmstrip's view
    camera_noise: CameraNoiseConfig | None = None  # None: a perfect camera (depth noise, calibration error)
    object: BoxObjectConfig = dc.field(default_factory=BoxObjectConfig)
    random_seed: int = 0
    hardware: HardwareConfig | None = None  # None: the simulated station; else the real robot over LCM

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Every field, nested ones included (yaml_load_typed fills them after constructing them)."""
        _check(_finite(self.time_step) and 0 < self.time_step <= 0.01, "", "time_step", self.time_step,
               "must be in (0, 0.01] seconds")
        _check(_finite(self.sap_near_rigid_threshold) and 0 <= self.sap_near_rigid_threshold <= 1, "",
               "sap_near_rigid_threshold", self.sap_near_rigid_threshold, "must be in [0, 1]")
        _check(self.contact_protocol is None or self.contact_protocol in paths.PROTOCOL_NAMES, "",
               "contact_protocol", self.contact_protocol, f"must be one of {sorted(paths.PROTOCOL_NAMES)}")
        _vector("", "q_home_panda", self.q_home_panda, 7, "finite joint angles (radians)")
        _vector("", "q_home_allegro", self.q_home_allegro, 16, "finite joint angles (radians)")
        _check(isinstance(self.random_seed, int) and 0 <= self.random_seed < 2**32, "", "random_seed",
               self.random_seed, "must be an integer in [0, 2**32)")
        self.camera.validate()
        self.viewer.validate()
        self.object.validate()
        if self.camera_noise is not None:
            self.camera_noise.validate()
        if self.hardware is not None:
            self.hardware.validate()

    def resolve(self, relative: str) -> Path:
        p = Path(relative)
        return p if p.is_absolute() else paths.REPO_DIR / p


class _PlainLoader(yaml.SafeLoader):
    """safe_load that reads Drake's tags (``!Rpy``, ``!UniformDiscrete``, ...) as the plain mapping,
    list or scalar under them: only for the type check; Drake's own loader interprets them."""


def _plain(loader, _suffix, node):
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node, deep=True)
    return loader.construct_scalar(node)


_PlainLoader.add_multi_constructor("!", _plain)


def _check_types(raw, schema, where: str) -> None:
    """Each YAML value against its field's type (numbers, strings, bools, lists of them, nested configs),
    so a wrong type is named by its field path instead of by Drake's parser."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where.rstrip('.') or 'the scenario'} must be a mapping, got {raw!r}")
    hints = typing.get_type_hints(schema)
    for key, value in raw.items():
        if key not in hints:
            continue  # Drake's loader names unknown keys
        target = hints[key]
        if typing.get_origin(target) in (typing.Union, types.UnionType):  # X | None
            if value is None:
                continue
            (target,) = (a for a in typing.get_args(target) if a is not type(None))
        if dc.is_dataclass(target):
            _check_types(value, target, f"{where}{key}.")
        elif target is float:
            _check(isinstance(value, int | float) and not isinstance(value, bool), where, key, value,
                   "must be a number")
        elif target is int:
            _check(isinstance(value, int) and not isinstance(value, bool), where, key, value, "must be an integer")
        elif target is bool:
            _check(isinstance(value, bool), where, key, value, "must be true or false")
        elif target is str:
            _check(isinstance(value, str), where, key, value, "must be a string")
        elif typing.get_origin(target) is list:
            (item,) = typing.get_args(target)
            kinds = (int, float) if item is float else (item,)
            ok = isinstance(value, list) and all(isinstance(v, kinds) and not isinstance(v, bool) for v in value)
            _check(ok, where, key, value, f"must be a list of {'number' if item is float else item.__name__}s")


def load_scenario(path: str | Path = paths.DEFAULT_STATION) -> Scenario:
    """The scenario in a YAML file; ScenarioError naming the file and the field for any bad value."""
    path = paths.require_file(path, "station scenario")
    try:
        raw = yaml.load(Path(path).read_text(), Loader=_PlainLoader)  # noqa: S506 - a SafeLoader subclass
        _check_types(raw if raw is not None else {}, Scenario, "")
        scenario = yaml_load_typed(schema=Scenario, filename=str(path), defaults=Scenario())
        scenario.validate()  # yaml_load_typed sets the fields after construction, so check them now
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
    except (RuntimeError, ValueError, TypeError, yaml.YAMLError) as e:
        raise ScenarioError(f"{path}: {' '.join(str(e).split())}") from None
    return scenario
