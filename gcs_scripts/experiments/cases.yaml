# The paper's five simulation cases (Section 4; DECISIONS.md), each flown with PD alone and with PD+ESO.
# Times are case time: t = 0 when the vehicle is released. Frame: the paper's (ENU, z up).
# The lag-tuned and robust values below were derived with `sitl analyze --world realistic` (docs/observer.md).
controllers:               # named flight-controller configurations: each is complete and flies the same in every
                           # world (a vehicle's controller does not know its world); gain_sets: its own rows of
                           # the position gains in place of Table 2's (per gain set; the rest fly Table 2's)
  pd:                      # PD alone (measured velocity), the paper's gains
    label: PD
    fc: {observer: {enabled: false}}
  pd_lag:                  # PD tuned for motor lag and sensor delay (derived for the realistic world: the paper's
    label: PD lag-tuned    # attitude gains, wn = 100, are unstable behind 25 ms motors + 7 ms delay)
    fc:
      observer: {enabled: false}
      attitude: {kp: [196.0, 196.0, 5.0], kd: [28.0, 28.0, 5.0], feedforward: true}
    gain_sets:             # Case II's y (20, 25) outruns the lag-tuned attitude loop: x, y, z derived for it
      case_II: {kp: [10.0, 10.0, 100.0], kd: [6.0, 6.0, 25.0]}
  pd_eso:  {label: PD+ESO, fc: {observer: {enabled: true}}}    # the paper's PD+ESO (Table 3 observer), as is
  pd_eso_robust:           # PD+ESO for lag, delay and noise: the recommended configuration (docs/observer.md)
    label: PD+ESO robust
    fc:
      attitude: {kp: [196.0, 196.0, 5.0], kd: [28.0, 28.0, 5.0], feedforward: true}
      observer:
        enabled: true
        bandwidth_radps: [30.0, 30.0, 30.0, 150.0, 150.0, 30.0]   # linear ESOs (Gao 2003)
        compensation: [1.0, 1.0, 1.0, 0.0, 0.0, 1.0]   # roll/pitch: z2 as the rate, no compensation
    gain_sets:             # its own position gains (the z observer costs margin: Case II's z row is unstable)
      case_I:  {kp: [5.0, 5.0, 5.0], kd: [5.0, 5.0, 5.0]}
      case_II: {kp: [5.0, 5.0, 10.0], kd: [5.0, 5.0, 3.0]}  # z stiffer on the helix: the attitude lag's thrust deficit
  pd_eso_tuned:            # PD+ESO robust tuned over a distribution of worlds around the realistic one (`sitl tune
    label: PD+ESO tuned    # campaigns/tune_robust.yaml`, rounded): every loop PM >= 30 deg, GM >= 6 dB (docs/observer.md)
    fc:
      attitude: {kp: [130.0, 130.0, 1.6], kd: [17.2, 17.2, 2.4], feedforward: true,
                 feedforward_source: reference, feedforward_acceleration: true}   # rate and tilt acceleration
      observer:                                                                   # from the trajectory
        enabled: true
        bandwidth_radps: [19.6, 19.6, 31.4, 163.0, 163.0, 49.0]
        compensation: [1.0, 1.0, 1.0, 0.0, 0.0, 1.0]
      hover_thrust: {enabled: true, process_noise: 0.00125}   # PX4's hover thrust estimator: the thrust's scale
    gain_sets:             # one position row for every case (a tune flies one configuration)
      case_I:  {kp: [2.48, 2.48, 3.27], kd: [2.9, 2.9, 3.0]}
      case_II: {kp: [2.48, 2.48, 3.27], kd: [2.9, 2.9, 3.0]}
gain_sets:                 # Table 2 (position PD gains, x y z)
  case_I:  {kp: [5.0, 5.0, 5.0],    kd: [5.0, 5.0, 5.0]}
  case_II: {kp: [10.0, 20.0, 35.0], kd: [10.0, 25.0, 35.0]}
cases:
  step:                    # 4.1 Case I
    duration_s: 10.0
    gains: case_I
    initial_position_m: [0.0, 0.0, 0.0]
    trajectory: {kind: hold, position_m: [5.0, 5.0, 10.0], yaw_deg: 0.0}
  helix:                   # 4.1 Case II
    duration_s: 10.0
    gains: case_II
    initial_position_m: [0.0, 1.0, 0.0]
    trajectory: {kind: helix, radius_m: 1.0, omega_radps: 3.0, climb_mps: 1.0}
  yaw_gust:                # 4.2 Case I
    duration_s: 10.0
    gains: case_I
    initial_position_m: [0.0, 0.0, 0.0]
    trajectory: {kind: hold, position_m: [0.0, 0.0, 0.0], yaw_deg: 60.0}
    disturbance:
      - {kind: half_sine, channel: yaw, start_s: 5.0, end_s: 7.0, amplitude: 3.0}
  z_gust:                  # 4.2 Case II
    duration_s: 10.0
    gains: case_I
    initial_position_m: [0.0, 0.0, 0.0]
    trajectory: {kind: hold, position_m: [5.0, 5.0, 10.0], yaw_deg: 0.0}
    disturbance:
      - {kind: pulse, channel: z, start_s: 5.0, end_s: 7.0, amplitude: 3.0}
  helix_z_gust:            # 4.2 Case III
    duration_s: 10.0
    gains: case_II
    initial_position_m: [0.0, 1.0, 0.0]
    trajectory: {kind: helix, radius_m: 1.0, omega_radps: 3.0, climb_mps: 1.0}
    disturbance:
      - {kind: pulse, channel: z, start_s: 5.0, end_s: 7.0, amplitude: 3.0}
  rotor_loe:                # issue 22: hover at 10 m; a rotor fault (the world's rotors.fault, e.g. at 5 s) in the campaign
    duration_s: 10.0
    gains: case_I
    initial_position_m: [0.0, 0.0, 10.0]
    trajectory: {kind: hold, position_m: [0.0, 0.0, 10.0], yaw_deg: 0.0}
  rotor_loe_helix:          # the same fault on the helix (Case II)
    duration_s: 10.0
    gains: case_II
    initial_position_m: [0.0, 1.0, 0.0]
    trajectory: {kind: helix, radius_m: 1.0, omega_radps: 3.0, climb_mps: 1.0}
