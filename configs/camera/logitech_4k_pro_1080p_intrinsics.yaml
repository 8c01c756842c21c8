# Intrinsics of the default synthetic camera (configs/camera/logitech_4k_pro_1080p.yaml), OpenCV style.
camera_matrix:
- [1185.5012702736494, 0.0, 959.5]
- [0.0, 1185.5012702736494, 539.5]
- [0.0, 0.0, 1.0]
dist_coeffs: [0.08, -0.18, 0.0, 0.0, 0.09]
image_size: [1920, 1080]
