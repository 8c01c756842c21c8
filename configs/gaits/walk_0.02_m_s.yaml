# Gait 'walk_0.02_m_s': written by `nao-lab plan-gait --step-length 0.02 --step-time 1.0 --clearance 0.025 --zmp-target 0.025 --seed 0` (nao_lab.control.gait_optimisation).
# A step on the left foot; right steps mirror it. Bezier order M = 6 (Eq. 11).
# Step 2.0 cm in 1.000 s: 0.0200 m/s; clearance 2.5 cm; footholds at y = +-0.0450 m; torso at 0.3104 m.
# check-gait at 0.0200 m/s: ZMP margin 24.9 mm, joint-limit margin 0.143 rad (LHipRoll), joint speed 0.32 of the limit,
# normal force >= 52.3 N, friction ratio <= 0.106, impact residuals 9.8e-15 / 1.5e-04.
# SLSQP: 4 iterations, 29 step evaluations, 1.0 s.
# Rows: outputs f(s) (see nao_lab/control/outputs.py for frames); columns a_0 .. a_6.
name: walk_0.02_m_s
order: 6
stance: left
theta_start_m: -0.009825608735209974
theta_end_m: 0.010174391264790026
coefficients:
  y_b: [0.0, 0.040503697, 0.035285928, 0.045948621, 0.035285928, 0.040503697, 0.0]
  z_b: [0.310397955, 0.310397955, 0.310397955, 0.310397955, 0.310397955, 0.310397955, 0.310397955]
  roll_b: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  pitch_b: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  x_sw: [-0.02, -0.02, -0.02, 0.0, 0.02, 0.02, 0.02]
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
