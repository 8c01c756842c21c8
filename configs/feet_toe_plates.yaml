# AprilTags on plates ahead of NAO's toes: where an overhead camera sees them past the robot's own
# body. On top of the foot (configs/feet.yaml) the crouched walk's knee and shin lie over the tag
# (the knee is about 45 mm ahead of the ankle, 135 mm up), and the forearms hang forward over the
# toes; a 3 mm plate screwed to the top of each foot carries the tag clear of both, as a camera
# ahead of the robot sees them (from behind, the head and torso lie over the toes).
# offset_m: tag centre in the sole frame (x forward, y left) [m]; the toes end at x = 0.100 m.
# height_m: tag surface above the floor when the foot is flat [m]; yaw_rad: from the sole's x
# axis to the tag's x axis; size_m: edge of the black square.
# This is what `--camera mujoco` draws the robot with (configs/calibration/rendered_overhead.yaml
# is its camera); measured on it: see the README's rendered-camera section.
feet:
  left:  {id: 10, size_m: 0.06, offset_m: [0.14, 0.0], height_m: 0.02, yaw_rad: 0.0}
  right: {id: 11, size_m: 0.06, offset_m: [0.14, 0.0], height_m: 0.02, yaw_rad: 0.0}
