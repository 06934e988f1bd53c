# The simulated station with an imperfect camera: Kinect-like depth noise and a camera calibration
# error. Same scene as stations/sim.yaml. Every field is documented in dexgrasp_system/station/scenario.py
# (CameraNoiseConfig): the camera renders from the true look-at pose, perception uses the calibrated
# X_WC' = X_WC * calibration_error, so the cloud in W is shifted and tilted as with a real calibration.
# Units: metres, radians, kilograms, seconds (calibration rotation in degrees).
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
camera_noise:
  # perception/noise.py DepthNoise: sigma(z) = 1.5 mm + 2 mm/m^2 (z - 0.5 m)^2 (about 2 mm at 1 m),
  # half the edge pixels lost, a tenth of them flying pixels.
  depth_noise: true
  sigma_min_m: 0.0015
  sigma_quadratic_m_per_m2: 0.002
  sigma_reference_depth_m: 0.5
  edge_jump_m: 0.02
  edge_dropout_prob: 0.5
  flying_pixel_prob: 0.1
  flying_pixel_max_behind_m: 0.05
  seed: 0
  # X_CC': the believed camera frame in the true one, a typical hand-eye calibration error:
  # 5 mm along C's x, -3 mm along y, 4 mm along z, and half a degree about each axis.
  calibration_error:
    translation: [0.005, -0.003, 0.004]
    rotation: !Rpy { deg: [0.5, -0.5, 0.5] }
object:
  name: box
  size: [0.06, 0.09, 0.16]
  mass: 0.4
  p_WO: [0.55, 0.0]
  yaw_deg: 0.0
  rgba: [0.85, 0.55, 0.1, 1.0]
random_seed: 0
