# Plant defaults: the paper's vehicle (Table 1, errata per DECISIONS.md) and the physics step.
vehicle:
  mass_kg: 1.06
  arm_length_m: 0.255          # l: the drag moments enter as l K / I
  gravity_mps2: 9.8
  drag_x_kgps: 0.01            # K1
  drag_y_kgps: 0.01            # K2
  drag_z_kgps: 0.01            # K3
  drag_roll: 0.012             # K4
  drag_pitch: 0.012            # K5
  drag_yaw: 0.012              # K6
  inertia_x_kgm2: 0.02         # roll
  inertia_y_kgm2: 0.02         # pitch
  inertia_z_kgm2: 0.05         # yaw
  thrust_max_mps2: 39.2        # u_M of U1 (4 g): the plant applies u_M tanh(U / u_M)
  roll_accel_max_radps2: 1000.0
  pitch_accel_max_radps2: 1000.0
  yaw_accel_max_radps2: 1000.0
physics:
  rate_hz: 1000
  integrator: rk4
link:                          # the lockstep plant link (docs/sitl.md)
  exchange_hz: 500             # state/controls exchanges per simulated second; must divide physics.rate_hz
  resend_timeout_ms: 20.0      # wall ms: ceiling (and first value) of the adaptive resend timeout
  resend_timeout_min_ms: 0.5   # wall ms: its floor (the timeout is smoothed RTT + 4 x RTT variation, RFC 6298)
  resend_backoff_max_s: 1.0    # consecutive resends of one state double their interval up to this (wall s)
  peer_timeout_s: 2.0          # wall s without a valid reply before "flight controller not responding"
  pace_max_lag_s: 0.1          # --speed S: fall behind the paced clock by more than this and it is re-anchored
  spin_us: 500.0               # faster than real time: busy-poll (yielding) this long for a reply before blocking
