# Flight-controller defaults: the paper's controller with DECISIONS.md's reading of what it leaves out.
model:                       # the controller's model of the vehicle (Table 1)
  mass_kg: 1.06
  arm_length_m: 0.255
  gravity_mps2: 9.8
  drag_xyz_kgps: [0.01, 0.01, 0.01]     # K1..K3
  drag_rpy: [0.012, 0.012, 0.012]       # K4..K6 (enter as l K / I)
  inertia_kgm2: [0.02, 0.02, 0.05]      # Ix, Iy, Iz (roll, pitch, yaw)
position:                    # Table 2, Case I (x, y, z)
  kp: [5.0, 5.0, 5.0]
  kd: [5.0, 5.0, 5.0]
attitude:                    # roll, pitch (wn = 100 rad/s, zeta = 0.7), yaw
  kp: [10000.0, 10000.0, 5.0]
  kd: [140.0, 140.0, 5.0]
  feedforward: false         # desired roll/pitch rates and accelerations not fed forward
  feedforward_source: command  # the rate fed forward: the tilt command's change (or reference: the trajectory's tilt)
  feedforward_acceleration: false  # with reference: the trajectory's tilt acceleration fed forward too
observer:                    # the six ESOs (Table 3, Han's fal)
  enabled: true
  beta: [100.0, 950.0, 6800.0]
  alpha: [1.0, 0.5, 0.25]
  delta: 0.01
  compensation: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # k_i of Eq. 19-20 (x, y, z, roll, pitch, yaw)
  output: position           # or filtered_velocity (Eq. 22, tau_s): needs observer_hz >= ~5000 with these betas
  tau_s: 0.02
  # Per channel [x, y, z, roll, pitch, yaw]; zeros keep the paper's observer (docs/observer.md):
  bandwidth_radps: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # > 0: linear ESO, beta = 3w, 3w^2, w^3 (Gao 2003)
  delta_per_channel: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] # fal's linear zone per channel (0: delta above)
  prefilter_tau_s: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # first-order prefilter on y (0: off)
limits:
  thrust_max_mps2: 39.2      # u_M of U1: 4 g
  angular_accel_max_radps2: [1000.0, 1000.0, 1000.0]
  tilt_max_deg: 60.0
rates:
  position_hz: 100
  attitude_hz: 500
  observer_hz: 500
allocation:                  # PX4's control allocation (fc.control.allocation); 0 rotors: the paper's virtual inputs
  rotor_count: 0             # CA_ROTOR_COUNT: 4 for a world with rotors (docs/sitl.md)
  # CA_ROTORn_PX / PY: quad X, the arm length l = 0.255 m at 45 degrees (l / sqrt(2)), body FRD
  rotor_px_m: [0.18031222920256962, -0.18031222920256962, 0.18031222920256962, -0.18031222920256962]
  rotor_py_m: [0.18031222920256962, -0.18031222920256962, -0.18031222920256962, 0.18031222920256962]
  rotor_km_m: [0.05, 0.05, -0.05, -0.05]           # CA_ROTORn_KM (> 0 counter-clockwise)
hover_thrust:                # PX4's hover thrust estimator (MPC_USE_HTE, HTE_*); off: the thrust is the model mass's
  enabled: false
  process_noise: 0.0036      # normalized_thrust/s (HTE_HT_NOISE)
  acc_gate: 3.0              # SD (HTE_ACC_GATE)
  err_init: 0.1              # normalized_thrust (HTE_HT_ERR_INIT)
  vxy_thr_mps: 10.0          # HTE_VXY_THR
  vz_thr_mps: 2.0            # HTE_VZ_THR
  thr_range: 0.2             # normalized_thrust around MDL_G / LIM_THR_MAX (HTE_THR_RANGE)
