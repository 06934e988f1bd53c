# The real station: Panda + Allegro + a camera driver over LCM (see dexgrasp_system/station/scenario.py,
# HardwareConfig). The simulation fields below stay: the planner reads the models and the home poses,
# and the emulator (simulation only) builds the simulated station behind the same messages.
# Units: metres, radians, kilograms, seconds.
directives: models/franka_allegro/panda_allegro.dmd.yaml
gains: controllers/sim_gains.yaml
time_step: 0.001
discrete_contact_approximation: sap
contact_model: point
q_home_panda: [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]
q_home_allegro: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0]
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
  point_cloud_channel: DRAKE_POINT_CLOUD_camera0
  allegro_message_joint_names: []
  command_period: 0.005
  # X_WC of the camera (from calibration). This one is the simulated camera's look-at pose
  # (p_WC above looking at p_WT), so the emulator and this interface agree.
  X_WC:
    translation: [1.25, -0.55, 0.75]
    rotation: !Rpy { deg: [-128.17861936214598, 0.0, 51.84277341263094] }
  # Watchdog: no new Panda/Allegro status for this long -> hold the arm, abort the trial (s).
  status_timeout_s: 0.1
  status_startup_timeout_s: 2.0
  watchdog_period: 0.005
  emulator_status_period: 0.005
  emulator_camera_period: 0.1
