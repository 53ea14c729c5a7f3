# Tune PD+ESO robust (hand-tuned at one point: the realistic world, seed 1) over a distribution of worlds around
# it, for the helix's tracking and the z gust's peak, with every loop's margins met at the realistic world:
#   sitl tune campaigns/tune_robust.yaml --out results/tune_robust [--executor dask] [--trials N]
# Each trial flies 50 worlds per case (100 flights), the same worlds for every trial (seed); the hold-out flies
# 100 other worlds per case (holdout.seed) with the result, the start and PD tuned for lag and delay.
# Motor lag, position noise and delay are drawn from a list (one value for every motor / axis: the campaign's
# uniform draws one value per key, which would give four different motors).
name: tune_robust
description: PD+ESO robust over wind 1-10 m/s (light or moderate turbulence), position noise 2-15 mm, mass x0.85-1.3, motor lag 15-40 ms, sensor delay 2-10 ms
start: pd_eso_robust
cases: [helix, z_gust]
world: realistic
samples: 50
seed: 2026
divergence: {max_error_m: 5.0}
fixed:                           # the rate and acceleration feed-forward from the trajectory (no measurement noise in it)
                                 # and PX4's hover thrust estimator (the thrust's scale: a heavier vehicle gets more
                                 # thrust in every axis); docs/observer.md
  fc.attitude.feedforward_source: reference
  fc.attitude.feedforward_acceleration: true
  fc.hover_thrust.enabled: true
dimensions:
  scenario.world.wind.mean_mps[0]: {uniform: [1.0, 10.0]}                       # m/s
  scenario.world.wind.turbulence: {choice: [light, moderate]}
  scenario.world.sensors.position.noise_sigma: {choice: [[0.002, 0.002, 0.002], [0.004, 0.004, 0.004],
                                                        [0.006, 0.006, 0.006], [0.008, 0.008, 0.008],
                                                        [0.010, 0.010, 0.010], [0.0125, 0.0125, 0.0125],
                                                        [0.015, 0.015, 0.015]]}  # m
  scenario.world.mismatch.mass_scale: {uniform: [0.85, 1.3]}                    # true mass / fc's model mass
  scenario.world.actuators.tau_s: {choice: [[0.015, 0.015, 0.015, 0.015], [0.020, 0.020, 0.020, 0.020],
                                            [0.025, 0.025, 0.025, 0.025], [0.030, 0.030, 0.030, 0.030],
                                            [0.035, 0.035, 0.035, 0.035], [0.040, 0.040, 0.040, 0.040]]}  # s
  scenario.world.sensors.delay_steps: {choice: [2, 3, 4, 5, 6, 7, 8, 9, 10]}  # ms (1 ms physics steps)
params:                          # one value at each key (roll and pitch alike; x and y alike), every one on a log
                                 # scale (gains and bandwidths: ratios matter); x/y gains and the x/y observer up
                                 # to where the helix stops gaining (docs/observer.md, "Why the helix is hard")
  att_kp: {keys: ["fc.attitude.kp[0]", "fc.attitude.kp[1]"], low: 50.0, high: 250.0, log: true}
  att_kd: {keys: ["fc.attitude.kd[0]", "fc.attitude.kd[1]"], low: 10.0, high: 35.0, log: true}
  yaw_kp: {keys: ["fc.attitude.kp[2]"], low: 1.0, high: 10.0, log: true}
  yaw_kd: {keys: ["fc.attitude.kd[2]"], low: 1.5, high: 8.0, log: true}
  pos_kp_xy: {keys: ["fc.position.kp[0]", "fc.position.kp[1]"], low: 2.0, high: 16.0, log: true}
  pos_kd_xy: {keys: ["fc.position.kd[0]", "fc.position.kd[1]"], low: 2.0, high: 10.0, log: true}
  pos_kp_z: {keys: ["fc.position.kp[2]"], low: 3.0, high: 15.0, log: true}
  pos_kd_z: {keys: ["fc.position.kd[2]"], low: 1.5, high: 8.0, log: true}
  eso_bw_xy: {keys: ["fc.observer.bandwidth_radps[0]", "fc.observer.bandwidth_radps[1]"], low: 10.0, high: 70.0,
              log: true}
  eso_bw_z: {keys: ["fc.observer.bandwidth_radps[2]"], low: 10.0, high: 60.0, log: true}
  eso_bw_att: {keys: ["fc.observer.bandwidth_radps[3]", "fc.observer.bandwidth_radps[4]"], low: 80.0,
               high: 400.0, log: true}
  eso_bw_yaw: {keys: ["fc.observer.bandwidth_radps[5]"], low: 10.0, high: 50.0, log: true}
  hte_noise: {keys: ["fc.hover_thrust.process_noise"], low: 0.0005, high: 0.05, log: true}   # HTE_HT_NOISE
objective:                       # each term over its target (p90s: the issue's targets; worst runs: PD lag-tuned's
                                 # worst on the hold-out, a quarter weight), so no term is traded for another's
                                 # metres (the helix's p90 is twice the z gust's in metres, half in its target)
  - {case: helix, metric: rms_error_5_10s_m, quantile: 0.9, weight: 11.11}     # 1 / 0.09 m
  - {case: z_gust, metric: peak_deviation_m, quantile: 0.9, weight: 5.556}     # 1 / 0.18 m
  - {case: helix, metric: rms_error_5_10s_m, quantile: 1.0, weight: 0.5}       # 0.25 / 0.5 m
  - {case: z_gust, metric: peak_deviation_m, quantile: 1.0, weight: 0.34}      # 0.25 / 0.73 m
constraints: {phase_margin_deg: 30.0, gain_margin_db: 6.0, max_diverged: 0}
optimizer: {sampler: tpe, trials: 100, seed: 1}
holdout: {samples: 100, seed: 4242, compare: [pd_lag]}
targets:                         # issue 23's, on the hold-out
  - {case: helix, metric: rms_error_5_10s_m, stat: p90, max: 0.09}
  - {case: z_gust, metric: peak_deviation_m, stat: p90, max: 0.18}
worst_no_worse_than: pd_lag
