# Gait 'walk_0.06_m_s': written by `nao-lab plan-gait --step-length 0.04 --step-time 0.6666667 --clearance 0.025 --zmp-target 0.025 --seed 0` (nao_lab.control.gait_optimisation).
# A step on the left foot; right steps mirror it. Bezier order M = 6 (Eq. 11).
# Step 4.0 cm in 0.667 s: 0.0600 m/s; clearance 2.5 cm; footholds at y = +-0.0450 m; torso at 0.3094 m.
# check-gait at 0.0600 m/s: ZMP margin 25.0 mm, joint-limit margin 0.185 rad (LHipRoll), joint speed 0.32 of the limit,
# normal force >= 52.0 N, friction ratio <= 0.110, impact residuals 2.1e-15 / 4.3e-04.
# SLSQP: 6 iterations, 42 step evaluations, 1.5 s.
# Rows: outputs f(s) (see nao_lab/control/outputs.py for frames); columns a_0 .. a_6.
name: walk_0.06_m_s
order: 6
stance: left
theta_start_m: -0.019753910007657107
theta_end_m: 0.020246089992342894
coefficients:
  y_b: [0.0, 0.026286081, 0.031247835, 0.034377049, 0.031247835, 0.026286081, 0.0]
  z_b: [0.309373034, 0.309373034, 0.309373034, 0.309373034, 0.309373034, 0.309373034, 0.309373034]
  roll_b: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  pitch_b: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  x_sw: [-0.04, -0.04, -0.04, 0.0, 0.04, 0.04, 0.04]
  y_sw: [-0.045, -0.045, -0.045, -0.045, -0.045, -0.045, -0.045]
  z_sw: [0.0, 0.0, 0.032, 0.032, 0.032, 0.0, 0.0]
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
