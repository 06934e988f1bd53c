"""The typed schema of a station scenario YAML (loaded with Drake's ``yaml_load_typed``)."""

# No `from __future__ import annotations`: yaml_load_typed reads the field types at run time.


import dataclasses as dc
from pathlib import Path

from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_load_typed

from dexgrasp_system import paths


@dc.dataclass
class CameraConfig:
    name: str = "camera0"
    p_WC: list[float] = dc.field(default_factory=lambda: [1.25, -0.55, 0.75])  # camera position, m
    p_WT: list[float] = dc.field(default_factory=lambda: [0.55, 0.0, 0.05])  # point it looks at, m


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
        if len(self.offset_m) != 3 or not sum(v * v for v in self.offset_m) > 0.01:
            raise ValueError(f"viewer.offset_m={self.offset_m} must be 3 values, at least 0.1 m from the target")
        if not (self.width > 0 and self.height > 0 and 0 < self.fov_y_deg < 180):
            raise ValueError(f"viewer: need width, height > 0 and 0 < fov_y_deg < 180, got {self.width=}, "
                             f"{self.height=}, {self.fov_y_deg=}")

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
    sigma_min_m: float = 0.0015
    sigma_quadratic_m_per_m2: float = 0.002
    sigma_reference_depth_m: float = 0.5
    edge_jump_m: float = 0.02
    edge_dropout_prob: float = 0.5
    flying_pixel_prob: float = 0.1
    flying_pixel_max_behind_m: float = 0.05
    seed: int = 0
    calibration_error: Transform = dc.field(default_factory=Transform)  # X_CC'; identity: a perfect calibration

    def depth_noise_model(self):
        """The perception.noise.DepthNoise of these fields (validates them), or None when depth_noise is off."""
        from dexgrasp_system.perception.noise import DepthNoise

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
    # Emulator only (simulation): how often it publishes robot status and camera messages, s. The
    # emulator publishes depth images (lcmt_image_array, 32F metres; zlib-compressed if
    # emulator_depth_image_zlib) when camera_source is "depth_image", else point clouds.
    emulator_status_period: float = 0.005
    emulator_camera_period: float = 0.1
    emulator_depth_image_zlib: bool = False

    def __post_init__(self):
        if self.camera_source not in CAMERA_SOURCES:
            raise ValueError(f"hardware.camera_source={self.camera_source!r} must be one of {CAMERA_SOURCES}")
        if self.pyk4a_intrinsics not in PYK4A_INTRINSICS:
            raise ValueError(f"hardware.pyk4a_intrinsics={self.pyk4a_intrinsics!r} must be one of {PYK4A_INTRINSICS}")
        for name in ("command_period", "emulator_status_period", "emulator_camera_period", "status_timeout_s",
                     "status_startup_timeout_s", "watchdog_period", "pyk4a_period", "pyk4a_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"hardware.{name}={getattr(self, name)} must be > 0 (seconds)")
        names = self.allegro_message_joint_names
        if names and (len(names) != 16 or len(set(names)) != 16):
            raise ValueError(f"hardware.allegro_message_joint_names must name 16 distinct joints, got {names}")

    @property
    def camera_channel(self) -> str | None:
        """The LCM channel the camera data arrives on (None for the direct pyk4a source)."""
        return {"point_cloud": self.point_cloud_channel, "depth_image": self.depth_image_channel}.get(
            self.camera_source)


@dc.dataclass
class Scenario:
    directives: str = str(paths.ROBOT_DIRECTIVES.relative_to(paths.REPO_DIR))  # repo-relative path
    gains: str = str(paths.DEFAULT_GAINS.relative_to(paths.REPO_DIR))  # controllers/*.yaml
    time_step: float = 0.001  # plant discrete step, s
    discrete_contact_approximation: str = "sap"
    contact_model: str = "point"
    q_home_panda: list[float] = dc.field(default_factory=lambda: [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])  # rad
    q_home_allegro: list[float] = dc.field(default_factory=lambda: [0.0] * 12 + [0.6, 0.0, 0.0, 0.0])  # rad
    camera: CameraConfig = dc.field(default_factory=CameraConfig)
    viewer: ViewerConfig = dc.field(default_factory=ViewerConfig)  # the replay's and the filmstrip's view
    camera_noise: CameraNoiseConfig | None = None  # None: a perfect camera (depth noise, calibration error)
    object: BoxObjectConfig = dc.field(default_factory=BoxObjectConfig)
    random_seed: int = 0
    hardware: HardwareConfig | None = None  # None: the simulated station; else the real robot over LCM

    def __post_init__(self):
        if not self.time_step > 0:
            raise ValueError(f"{self.time_step=} must be > 0")
        if len(self.q_home_panda) != 7 or len(self.q_home_allegro) != 16:
            raise ValueError(f"home poses need 7 Panda and 16 Allegro angles, got "
                             f"{len(self.q_home_panda)} and {len(self.q_home_allegro)}")
        self.viewer.__post_init__()  # nested: yaml_load_typed fills its fields after constructing it
        if self.camera_noise is not None:
            self.camera_noise.depth_noise_model()  # ValueError naming a bad noise parameter

    def resolve(self, relative: str) -> Path:
        p = Path(relative)
        return p if p.is_absolute() else paths.REPO_DIR / p


def load_scenario(path: str | Path = paths.DEFAULT_STATION) -> Scenario:
    path = paths.require_file(path, "station scenario")
    scenario = yaml_load_typed(schema=Scenario, filename=str(path), defaults=Scenario())
    scenario.__post_init__()  # yaml_load_typed sets the fields after construction, so check them now
    return scenario
