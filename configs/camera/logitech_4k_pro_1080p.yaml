# Default synthetic camera: a Logitech 4K PRO webcam in its 1920x1080 mode, as in the paper's
# experiment (Fig. 3). The vendor offers 65, 78 and 90 deg fields of view; we model the 78 deg
# setting as the horizontal field of view of the 1080p pinhole. The distortion is a typical value
# for this lens class, not the calibration of one unit.
name: Logitech 4K PRO (1920x1080)
image_size: [1920, 1080]
hfov_deg: 78.0
dist_coeffs: [0.08, -0.18, 0.0, 0.0, 0.09]   # k1, k2, p1, p2, k3
# Mounted 1.5 m above the floor beside the walking path (the path runs along X_W at Y_W = 0
# from x = -0.1 to 1.3 m), looking obliquely down at its middle.
position_m: [0.6, -0.6, 1.5]
look_at_m: [0.6, 0.2, 0.0]
