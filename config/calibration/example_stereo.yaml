# Stereo calibration, ROS camera_info format: one section per camera.
#
# Loaded by capture::calibration::load_stereo_calibration (one file with `left:` and
# `right:`); two separate camera_info files, as ROS's camera_calibration writes them, are
# loaded with load_ros_pair instead. The parser is strict: unknown keys, block lists
# ("- item"), tabs and duplicate keys are errors naming the file, line and key.
#
# This is the simulator's test rig (services/capture/tests/rectification.rs): 640x480,
# f = 493 px, c = (320, 240), baseline 0.12 m, barrel lenses (k1 = -0.25), the right camera
# pitched 0.3 deg and rolled 0.5 deg; the rectification is Bouguet's (OpenCV stereoRectify
# with CALIB_ZERO_DISPARITY).
#
# Conventions: camera_matrix K maps camera coordinates to raw pixels; plumb_bob distortion
# is [k1, k2, p1, p2, k3]; rectification_matrix R turns the camera frame into the rectified
# frame; projection_matrix P projects rectified points, and the right camera's
# P[0][3] = -fx * baseline_m. Matrices are row-major.
left:
  image_width: 640           # pixels, 8..4096, the same for both cameras
  image_height: 480
  camera_name: left          # optional, ignored
  camera_matrix:
    rows: 3
    cols: 3
    data: [493.0, 0.0, 320.0,
           0.0, 493.0, 240.0,
           0.0, 0.0, 1.0]
  distortion_model: plumb_bob   # the only model supported
  distortion_coefficients:
    rows: 1
    cols: 5                  # 5 (k1 k2 p1 p2 k3); 4 or 0 are accepted, missing ones are 0
    data: [-0.25, 0.0, 0.0, 0.0, 0.0]
  rectification_matrix:      # a rotation: R R^T = I within 1e-6, det +1
    rows: 3
    cols: 3
    data: [1.0, 2.4396523433837908e-14, -3.9073629856840875e-18,
           -2.439666107084326e-14, 0.9999965730451107, 0.0026179950409883548,
           4.975217422287584e-17, -0.0026179950409883548, 0.9999965730451107]
  projection_matrix:         # [fx 0 cx 0; 0 fy cy 0; 0 0 1 0]
    rows: 3
    cols: 4
    data: [493.0, 0.0, 320.0, 0.0,
           0.0, 493.0, 240.0, 0.0,
           0.0, 0.0, 1.0, 0.0]
right:
  image_width: 640
  image_height: 480
  camera_name: right
  camera_matrix:
    rows: 3
    cols: 3
    data: [493.0, 0.0, 320.0,
           0.0, 493.0, 240.0,
           0.0, 0.0, 1.0]
  distortion_model: plumb_bob
  distortion_coefficients:
    rows: 1
    cols: 5
    data: [-0.25, 0.02, 0.0005, -0.0003, 0.0]
  rectification_matrix:
    rows: 3
    cols: 3
    data: [0.9999619231511633, -0.008726495624388788, 2.284610930207736e-5,
           0.008726525530082801, 0.9999584962615177, -0.002617920277075962,
           1.0873975249374451e-10, 0.002618019962077393, 0.9999965729798669]
  projection_matrix:         # same fx, fy, cx, cy as the left; P[0][3] = -fx * 0.12 m
    rows: 3
    cols: 4
    data: [493.0, 0.0, 320.0, -59.160000000000004,
           0.0, 493.0, 240.0, 0.0,
           0.0, 0.0, 1.0, 0.0]
