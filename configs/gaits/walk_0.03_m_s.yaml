# Gait 'walk_0.03_m_s': written by `nao-lab plan-gait --step-length 0.025 --step-time 0.8333333 --clearance 0.025 --zmp-target 0.025 --seed 0` (nao_lab.control.gait_optimisation).
# A step on the left foot; right steps mirror it. Bezier order M = 6 (Eq. 11).
# Step 2.5 cm in 0.833 s: 0.0300 m/s; clearance 2.5 cm; footholds at y = +-0.0450 m; torso at 0.3102 m.
# check-gait at 0.0300 m/s: ZMP margin 24.9 mm, joint-limit margin 0.161 rad (LHipRoll), joint speed 0.32 of the limit,
# normal force >= 52.2 N, friction ratio <= 0.107, impact residuals 4.6e-15 / 2.5e-04.
# SLSQP: 5 iterations, 36 step evaluations, 1.3 s.
# Rows: outputs f(s) (see nao_lab/control/outputs.py for frames); columns a_0 .. a_6.
name: walk_0.03_m_s
order: 6
stance: left
theta_start_m: -0.01225397103671395
theta_end_m: 0.012746028963286051
coefficients:
  y_b: [0.0, 0.033442068, 0.034625986, 0.040123351, 0.034625986, 0.033442068, 0.0]
  z_b: [0.310235926, 0.310235926, 0.310235926, 0.310235926, 0.310235926, 0.310235926, 0.310235926]
  roll_b: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  pitch_b: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  x_sw: [-0.025, -0.025, -0.025, 0.0, 0.025, 0.025, 0.025]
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
