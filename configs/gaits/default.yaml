# Gait 'default': written by tools/design_gait.py (nao_lab.control.gait_design).
# A step on the left foot; right steps mirror it. Bezier order M = 6 (Eq. 11).
# Step 3.0 cm, 0.75 s at 0.04 m/s, clearance 2.0 cm, footholds at y = +-0.05 m, torso at 0.31 m.
# check-gait at 0.04 m/s: ZMP margin 20.6 mm, joint-limit margin 0.191 rad, impact residuals 3.6e-15 / 2.4e-04.
# Rows: outputs f(s) (see nao_lab/control/outputs.py for frames); columns a_0 .. a_6.
name: default
order: 6
stance: left
theta_start_m: -0.015
theta_end_m: 0.015
coefficients:
  y_b: [0.0, 0.031385429, 0.033656317, 0.038151472, 0.033656317, 0.031385429, 0.0]
  z_b: [0.31, 0.31, 0.31, 0.31, 0.31, 0.31, 0.31]
  roll_b: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  pitch_b: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  x_sw: [-0.03, -0.03, -0.03, 0.0, 0.03, 0.03, 0.03]
  y_sw: [-0.05, -0.05, -0.05, -0.05, -0.05, -0.05, -0.05]
  z_sw: [0.0, 0.0, 0.0256, 0.0256, 0.0256, 0.0, 0.0]
  roll_sw: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  pitch_sw: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  yaw_sw: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  q_HeadYaw: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  q_HeadPitch: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  q_LShoulderPitch: [1.45, 1.45, 1.45, 1.45, 1.45, 1.45, 1.45]
  q_LShoulderRoll: [0.15, 0.15, 0.15, 0.15, 0.15, 0.15, 0.15]
  q_LElbowYaw: [-1.2, -1.2, -1.2, -1.2, -1.2, -1.2, -1.2]
  q_LElbowRoll: [-0.45, -0.45, -0.45, -0.45, -0.45, -0.45, -0.45]
  q_LWristYaw: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  q_RShoulderPitch: [1.45, 1.45, 1.45, 1.45, 1.45, 1.45, 1.45]
  q_RShoulderRoll: [-0.15, -0.15, -0.15, -0.15, -0.15, -0.15, -0.15]
  q_RElbowYaw: [1.2, 1.2, 1.2, 1.2, 1.2, 1.2, 1.2]
  q_RElbowRoll: [0.45, 0.45, 0.45, 0.45, 0.45, 0.45, 0.45]
  q_RWristYaw: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
