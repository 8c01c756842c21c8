# Default floor reference markers around the walking area. The walking path runs along X_W at
# Y_W = 0 from x = -0.1 to 1.3 m; the markers sit 0.4 m to either side, clear of the feet.
# center_m: tag centre on the floor in world metres; yaw_rad: from X_W to the tag's x axis;
# size_m: edge of the black square.
family: tag36h11
markers:
  - {id: 0, size_m: 0.10, center_m: [-0.20, -0.40], yaw_rad: 0.0}
  - {id: 1, size_m: 0.10, center_m: [0.60, -0.40], yaw_rad: 0.0}
  - {id: 2, size_m: 0.10, center_m: [1.40, -0.40], yaw_rad: 0.0}
  - {id: 3, size_m: 0.10, center_m: [-0.20, 0.40], yaw_rad: 0.0}
  - {id: 4, size_m: 0.10, center_m: [0.60, 0.40], yaw_rad: 0.0}
  - {id: 5, size_m: 0.10, center_m: [1.40, 0.40], yaw_rad: 0.0}
check_markers:   # held out of the fit: their error shows how well the fit generalizes
  - {id: 6, size_m: 0.10, center_m: [0.20, 0.30], yaw_rad: 0.0}
  - {id: 7, size_m: 0.10, center_m: [1.00, -0.30], yaw_rad: 0.0}
