# AprilTags on NAO's feet. offset_m: tag centre in the sole frame (x forward, y left) [m];
# height_m: tag surface above the floor when the foot is flat [m] (on top of the foot, at about
# the ankle's height: the sole plane lies 45.19 mm below the ankle roll axis);
# yaw_rad: from the sole's x axis to the tag's x axis; size_m: edge of the black square.
feet:
  left:  {id: 10, size_m: 0.06, offset_m: [0.02, 0.0], height_m: 0.045, yaw_rad: 0.0}
  right: {id: 11, size_m: 0.06, offset_m: [0.02, 0.0], height_m: 0.045, yaw_rad: 0.0}
