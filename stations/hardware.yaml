# The real station: Panda + Allegro + a camera driver over LCM (see dexgrasp_system/station/scenario.py,
# HardwareConfig). The simulation fields below stay: the planner reads the models and the home poses,
# and the emulator (simulation only) builds the simulated station behind the same messages.
# Units: metres, radians, kilograms, seconds.
directives: models/franka_allegro/panda_allegro.dmd.yaml
gains: controllers/sim_gains.yaml
time_step: 0.001
discrete_contact_approximation: sap
contact_model: point
sap_near_rigid_threshold: 0.0  # SAP's beta: Drake's 1.0 softens the fingertip contacts artificially (scenario.py)
contact_protocol: strict  # the hand and the object get this grasp-trial protocol's contact material (sim/contact.py)
camera:
  name: camera0
  p_WC: [1.25, -0.55, 0.75]
  p_WT: [0.55, 0.0, 0.05]
object:
  name: box
  size: [0.06, 0.09, 0.16]
  mass: 0.4
  p_WO: [0.55, 0.0]
  yaw_deg: 0.0
  rgba: [0.85, 0.55, 0.1, 1.0]
random_seed: 0
hardware:
  lcm_url: "udpm://239.255.76.67:7667?ttl=0"
  panda_command_channel: PANDA_COMMAND
  panda_status_channel: PANDA_STATUS
  allegro_command_channel: ALLEGRO_COMMAND
  allegro_status_channel: ALLEGRO_STATUS
  # Where camera0.point_cloud comes from:
  #   point_cloud  lcmt_point_cloud (x, y, z float32) on point_cloud_channel
  #   depth_image  lcmt_image_array (Drake's camera-driver message) on depth_image_channel: the depth
  #                image (640 x 576; 16U mm or 32F m; raw, zlib or PNG) back-projected with the Azure
  #                Kinect NFOV model and X_WC below
  #   pyk4a        an Azure Kinect read directly by this process (pip install pyk4a, plus the Azure
  #                Kinect Sensor SDK); the pyk4a_* fields below apply, the channels do not
  camera_source: point_cloud
  point_cloud_channel: DRAKE_POINT_CLOUD_camera0
  depth_image_channel: DRAKE_RGBD_CAMERA_IMAGES_camera0
  pyk4a_device_id: 0
  pyk4a_period: 0.1  # s between captures
  pyk4a_timeout_s: 1.0  # the longest a capture may take, s
  pyk4a_intrinsics: camera_model  # or factory: the device's own calibration, with lens distortion
  allegro_message_joint_names: []
  command_period: 0.005
  # X_WC of the camera (from calibration; for depth images and pyk4a, the depth camera's optical
  # frame). This one is the simulated camera's look-at pose (p_WC above looking at p_WT), so the
  # emulator and this interface agree.
  X_WC:
    translation: [1.25, -0.55, 0.75]
    rotation: !Rpy { deg: [-128.17861936214598, 0.0, 51.84277341263094] }
  # Watchdog: no new Panda/Allegro status for this long -> hold the arm, abort the trial (s).
  status_timeout_s: 0.1
  camera_timeout_s: 0.5  # a cloud older than this is not judged from
  status_startup_timeout_s: 2.0
  watchdog_period: 0.005
  # Emulator only (simulation): status and camera periods (s). It publishes what camera_source
  # reads: depth images for depth_image (zlib-compressed if emulator_depth_image_zlib), else clouds.
  emulator_status_period: 0.005
  emulator_camera_period: 0.1
  emulator_depth_image_zlib: false
