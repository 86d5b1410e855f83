%YAML:1.0
---
# Stereo calibration, OpenCV FileStorage format (what cv::FileStorage writes after
# cv::stereoCalibrate and cv::stereoRectify): K1 D1 R1 P1 for the left camera, K2 D2 R2 P2
# for the right, each an !!opencv-matrix with rows, cols, dt (d or f) and row-major data,
# plus the image size as image_width/image_height (or width/height). R T E F Q may be kept
# in the file and are ignored. Loaded by capture::calibration::load_stereo_calibration.
#
# The same rig as example_stereo.yaml: the simulator's test rig, 640x480, f = 493 px,
# baseline 0.12 m, k1 = -0.25, the right camera pitched 0.3 deg and rolled 0.5 deg.
image_width: 640
image_height: 480
K1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 4.9300000000000000e+02, 0., 3.2000000000000000e+02, 0.,
       4.9300000000000000e+02, 2.4000000000000000e+02, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -2.5000000000000000e-01, 0., 0., 0., 0. ]
R1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 2.4396523433837908e-14, -3.9073629856840875e-18,
       -2.439666107084326e-14, 9.999965730451107e-01, 2.6179950409883548e-03,
       4.975217422287584e-17, -2.6179950409883548e-03, 9.999965730451107e-01 ]
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 493., 0., 320., 0., 0., 493., 240., 0., 0., 0., 1., 0. ]
K2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 4.9300000000000000e+02, 0., 3.2000000000000000e+02, 0.,
       4.9300000000000000e+02, 2.4000000000000000e+02, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -2.5000000000000000e-01, 2.0000000000000000e-02, 5.0000000000000000e-04,
       -3.0000000000000000e-04, 0. ]
R2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.999619231511633e-01, -8.726495624388788e-03, 2.284610930207736e-05,
       8.726525530082801e-03, 9.999584962615177e-01, -2.617920277075962e-03,
       1.0873975249374451e-10, 2.618019962077393e-03, 9.999965729798669e-01 ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 493., 0., 320., -5.9160000000000004e+01, 0., 493., 240., 0., 0., 0., 1.,
       0. ]
