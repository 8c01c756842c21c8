# The embedded default experiment: the paper's Section IV-V set-up on the kinematic mock.
# Every field is optional; the values here are the defaults. Paths are relative to this file.
name: default
robot:
  version: V6                  # V6 or V5
gait: gaits/default.yaml
trajectory:                    # x_d(t) along X_W; must be C1
  kind: linear                 # linear | piecewise_linear | varying_speed
  speed_m_s: 0.04              # the paper: x_d(t) = 0.04 t - 0.01 m
  offset_m: -0.01
initial_error_m: 0.01          # x_b(0) - x_d(0), the paper's 1 cm
controller:
  rate_hz: 50                  # ALMotion's 20 ms cycle
  startup_band_m: 0.005        # use θ = x_b - x_st once |x_b - x_d| is inside this band
  switch_min_phase: 0.9        # a landing ends the step only when s >= this
  contact_height_m: 0.002      # swing sole height that counts as landed
  loaded_contact_height_m: 0.010  # with foot pressure sensors: a swing foot they report loaded lands below this height
  lift_height_m: 0.005         # ... once it has risen above this in the step (no zero-length steps after a shove)
  theta_rate_factor: 3.0       # θ's x_b moves at most this times x_d(t)'s speed a tick (null: no limit; a shove threw s by 0.4 in a tick)
  swing_blend_phase: 0.4       # lift-off offset of the swing foot fades out by this s
  ik_tolerance: 1.0e-6
  ik_max_iterations: 30
  ik_failure_residual: 1.0e-3
  servo_lead_s: 0.03           # aim one joint-servo lag ahead (0: the paper's h_d(t, θ))
  restart_phase: true          # a step's phase starts at 0 from θ at its landing (false: the paper's fixed θ_start)
mock:                          # the kinematic mock robot: a NAO as built, not as drawn (all draws from the run's seed)
  ideal: false                 # true: the controller's own model (nominal links, one servo lag, exact encoders, shortfall as a jump at landing)
  link_scale_range: 0.02       # each link length within +-2 % of the table's
  encoder_offset_sigma_deg: 0.1  # fixed offset of each joint's encoder (reading minus truth)
  servo_time_constant_s: 0.03  # first-order joint servo of the ideal robot
  servo_time_constant_min_s: 0.02  # otherwise each joint's servo time constant is drawn from [min, max]
  servo_time_constant_max_s: 0.05  # ... upper end of that range
  step_shortfall: 0.15         # each step falls 15 % short on average (compliance and slip): the stance foot slides back during the stance
  step_shortfall_sigma: 0.05   # spread of the shortfall from step to step
  landing_slip_sigma_m: 0.002  # random slip of a landing foot, along x and y
  landing_slip_yaw_sigma_deg: 0.5  # ... and in yaw
  touchdown_s: 0.1             # a landing foot settles flat and slips over this long (the ideal robot's: at once)
  encoder_noise_sigma_deg: 0.1 # white noise on every joint reading
simulate:                      # nao-lab simulate: foot poses are the truth plus this noise
  duration_s: 30
  seed: 0
  foot_estimate_sigma_m: 0.001
  foot_estimate_yaw_sigma_deg: 0.3
trial:                         # nao-lab run-trial
  duration_s: 30
  seed: 0
  realtime: auto               # auto: the loop and vision get real-time priority (or a negative nice) where allowed; off: nice 0
  simulated_time: false        # true: simulated time, as fast as the machine goes (as --fast)
  camera_fps: 30               # synthetic camera frame rate (a recording plays at its own, a device at this)
  camera_latency_s: null       # a device's exposure-to-host latency, subtracted from its grab stamps [s]; null: one frame period (33 ms at 30 fps), the order published for USB cameras
  capture_lead_s: 0.011        # the synthetic camera captures this long before the tick that uses the frame (live: its start; it then follows the measured render+detect time)
  min_frame_share: 0.9         # below this share of camera frames processed the trial runs degraded, and says so
  max_lost_tick_share: 0.01    # above this share of ticks with the estimate lost, likewise
  frame_check_s: 5.0           # the window over which the share of frames processed is judged [s]
  image_log_rate_hz: 5         # camera frames logged per second (0: none); JPEGs are stored as encoded
  live_view_fps: 10            # camera frames per second for the dashboard (a logged frame serves both)
  jpeg_quality: 55             # logged and live-view JPEGs (IJG scale): 118 KB a 1080p frame; the tags decode from it as from the raw frame
  tag_hold_s: 0.2              # a lost stance tag is held and extrapolated this long, then θ_d takes over
  landing_offset_steps: 16     # a landing's pose until seen: kinematics plus the side's mean offset over 16 landings
  landing_settle_s: 0.02       # frames this soon after a judged landing show the foot still in the air
  tip_deadband_deg: null       # torso tilt (inertial unit) beyond the kinematics' that tips the stance sole in the estimate (null: the sole is flat; 2 suits a unit known to 1 deg)
  tag_lost_timeout_s: 2.0      # ... and after this long the trial makes a safe stop
  max_abs_x_error_m: 0.10      # safety envelope: abort when |x_b - x_d| exceeds this (closed loop only)
  max_consecutive_ik_failures: 5
  min_base_height_m: 0.20      # below this the robot has fallen
  max_base_tilt_deg: 30
  joint_limit_margin_deg: 0.5  # a measured joint this close to its limit aborts
  settle_s: 1.0                # time given to the safe stop
  max_step_gap_s: null         # no landing (so no advance of s) for this long aborts as stalled; null: 3 step durations
  landing_needs_weight_shift: true  # a kinematic landing counts only once the FSR saw the swing foot bear no weight in the step and bear weight now (robots that sense contact)
  max_unmoved_landing_s: 1.0   # landings refused for this long (the weight does not move) stop the trial standing (weight_not_moved)
  disk_reserve_s: 10.0         # seconds of log that must always fit on the disk; below that: a safe stop (disk_low)
naoqi:                         # --robot naoqi: a NAO (or nao-lab fake-naoqi) over NAOqi
  url: tcp://127.0.0.1:9559    # a NAO listens on port 9559 (e.g. tcp://nao.local:9559); --naoqi-url overrides it
  mode: almotion               # almotion: ALMotion.setAngles each tick | dcm: DCM timed commands
  fraction_max_speed: 1.0      # setAngles speed bound, a fraction of each joint's limit (1: the gait's own speeds)
  call_deadline_s: 0.02        # a reply later than this (one control period) misses its deadline
  max_missed_deadlines: 25     # ... and this many missed ticks in a row abort with robot_link_lost
  max_reading_age_s: null      # a joint reading older than this holds the previous target; null: 2 control periods
  read_lead_s: 0.004           # joints, inertial unit and foot pressure are requested this long before each tick
  transition_speed_fraction: 0.25  # joint speeds of the move from StandInit into the start posture, of NAO's limits
  posture_speed: 0.5           # speed of goToPosture (StandInit before the start, and the safe stop)
  min_battery_percent: 20      # refuse to start below this charge
  fsr_contact_kg: 0.8          # a swing foot whose FSR total rises past this has landed ...
  fsr_release_kg: 0.4          # ... and is lifted again once it falls below this
  fsr_min_total_kg: 1.5        # both feet's FSR totals below this are no robot on its feet: land by kinematics alone
vision:                        # null or left out: the shipped default (synthetic webcam); paths relative to this file
  calibration: null            # floor calibration (nao-lab calibrate)
  feet: null                   # the feet's tags: ids, sizes, poses on the soles
  layout: null                 # floor reference markers the synthetic camera shows
  method: plane                # plane: tags on their own plane (needs the camera pose); floor: homography only
  camera_check_hz: 1.0         # the calibration's floor markers re-detected in a whole frame this often mid-trial (0: never)
  camera_moved_warn_px: 2.0    # their drift from the calibration's projection that warns (a static camera: ~0.1 px)
  camera_moved_abort_mm: 4.0   # ... and its floor equivalent that stops the trial (camera_moved): what the feet are off by
  recalibrate_live: false      # true: past that, re-solve the camera pose from the markers and go on (logged) instead
camera:                        # the synthetic camera's webcam faults (nao_lab/vision/webcam_effects.py), seeded by the trial's seed
  effects:                     # each off (false); true: a typical webcam's setting; or a mapping of the effect's parameters
    motion_blur: false         # moving feet smeared over the exposure: {exposure_s: 0.0167 (1/60 s), samples: 5}
    noise: false               # sensor noise at a webcam's sigma: {sigma_dn: 4}; off: the camera's own 2 DN
    auto_exposure: false       # gain steps as the auto-exposure hunts: {period_s: 3, step_fraction: 0.03, max_steps: 2}
    mjpeg: false               # the USB link's JPEG, encoded and decoded: {quality: 75}
    rolling_shutter: false     # rows read out one after the other: {readout_s: 0.030}
    frame_faults: false        # frames lost or repeated: {drop_probability: 0.01, duplicate_probability: 0.005}
    pose: false                # the camera moved: {kind: knock, at_s: 10, translation_mm: [5, 0, 0], rotation_mrad: [0, 0, 2]} or {kind: drift, rate_mm_s: 0.1, direction: [0, 1, 0], rate_mrad_s: 0, axis: [1, 0, 0]} (at_s null: a knock at 10 s, a drift from 0)
  rendered_body: true          # --camera mujoco draws the robot's body (its legs and arms hide the foot tags where they would); false: the feet and tags alone
mujoco:                        # --robot mujoco: the physics NAO (nao_lab/model/mjcf.py); the controller keeps the nominal model
  timestep_s: 0.001            # physics step
  floor_friction: 0.8          # Coulomb friction of the soles on the floor
  servo_time_constant_s: 0.075 # each joint servo follows its target as this first-order lag (unloaded); NAO's gains are unpublished
  servo_velocity_gain_ratio: 2.0  # the servo's velocity gain, as a multiple of the motor's back-EMF damping
  servo_torque_scale: 1.0      # share of each motor's current limit at stiffness 1
  servo_joint_torque_scales: {}  # joint -> a further share of its servo's limit, (0, 1] (a weak motor; {LHipRoll: 0.5, RHipRoll: 0.5} stalls the weight shift)
  servo_torque_limit: rated    # the current limit: rated (the URDF's efforts, 3.0-3.3 N m at the legs) or stall (the motors' stall torques through the gearbox)
  gearbox_efficiency: 0.7      # a joint's torque over its motor's times the ratio (unpublished; 3-4 spur stages)
  motor_ambient_c: 30.0        # the room the motors cool to (their temperatures heat with the current, I^2 R)
  motor_initial_c: null        # the motors' temperature at the start (null: the room's)
  link_mass_scale: 1.0         # the simulated robot's link masses (and inertias) times this ...
  link_mass_error: 0.0         # ... and each link's own factor within +-this, drawn by the trial's seed
  push: null                   # a shove on the torso: {at_s: (null: mid-trial), at_spread_s: 0 (+-, by the seed), impulse_n_s: 0.5, direction_deg: 90 (left; 0 forward), duration_s: 0.1}
