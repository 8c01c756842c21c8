# nao-lab floor calibration (written by nao-lab calibrate)
# The rendered lab's camera (--camera mujoco with the robot's body drawn): the Logitech 4K PRO's
# 1080p intrinsics, mounted 2.0 m above the floor at (1.35, 0.0) m, beyond the walking path's end,
# looking straight down. The robot walks toward it: its head, hands and knees then lie behind
# the tags ahead of its toes as the camera sees them. Fitted by nao-lab calibrate to the default
# layout's markers in the synthetic camera's image from that pose.
format_version: 1
created: '2026-12-24T23:14:25+00:00'
source: synthetic image, camera 2.0 m above (1.35, 0.0) m looking down
image_size: [1920, 1080]
camera_matrix:
- [1185.5012702736494, 0.0, 959.5]
- [0.0, 1185.5012702736494, 539.5]
- [0.0, 0.0, 1.0]
dist_coeffs: [0.08, -0.18, 0.0, 0.0, 0.09]
homography_floor_to_image:
- [592.7495053407202, 4.727614793488497, 159.14329849131408]
- [-0.10592507117769734, -590.0624800783045, 551.2891751355817]
- [-4.7648317240038074e-05, 0.005010175708897772, 1.0]
transform_world_to_camera:
- [0.9999999863038073, -0.0001343614032243217, -9.664056260067993e-05, -1.3501402478916713]
- [-0.00013532295756381871, -0.9999497935454145, -0.01001958463112205, 0.01988743245354078]
- [-9.528946516990019e-05, 0.010019597571578642, -0.9999497980320919, 1.9998495369702178]
- [0.0, 0.0, 0.0, 1.0]
intrinsics_estimated: false
layout_sha256: 12bccaa344b2e35b1ae6c48538ca32f5bd1f931a27c69f69ecab9ecfab1095fa
markers_used: [0, 1, 2, 3, 4, 5]
residual_rms_mm: 0.2156
residual_max_mm: 0.3629
check_rms_mm: 0.2942
check_max_mm: 0.4888
layout:
  family: tag36h11
  markers:
  - id: 0
    size_m: 0.1
    center_m: [-0.2, -0.4]
    yaw_rad: 0.0
  - id: 1
    size_m: 0.1
    center_m: [0.6, -0.4]
    yaw_rad: 0.0
  - id: 2
    size_m: 0.1
    center_m: [1.4, -0.4]
    yaw_rad: 0.0
  - id: 3
    size_m: 0.1
    center_m: [-0.2, 0.4]
    yaw_rad: 0.0
  - id: 4
    size_m: 0.1
    center_m: [0.6, 0.4]
    yaw_rad: 0.0
  - id: 5
    size_m: 0.1
    center_m: [1.4, 0.4]
    yaw_rad: 0.0
  check_markers:
  - id: 6
    size_m: 0.1
    center_m: [0.2, 0.3]
    yaw_rad: 0.0
  - id: 7
    size_m: 0.1
    center_m: [1.0, -0.3]
    yaw_rad: 0.0
