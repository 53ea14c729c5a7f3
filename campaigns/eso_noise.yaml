# Where does the ESO stop helping? Position-sensor noise x the observer's bandwidth x controller, under a z gust
# of random strength. The bandwidth is swept as a time scaling of Table 3's fal-ESO gains by k:
# beta = (100 k, 950 k^2, 6800 k^3) (k = 0.5, 1, 2, 4): each doubling halves the observer's time constants and
# passes more of the measurement noise on to the disturbance estimate, and so to the thrust.
#   sitl campaign run campaigns/eso_noise.yaml --out results/eso_noise
#   sitl campaign report results/eso_noise --heatmap scenario.world.sensors.position.noise_sigma,fc.observer.beta
name: eso_noise
description: position noise x ESO bandwidth (fal gains time-scaled by k) x controller (PD, PD+ESO), z gust
case: z_gust
controllers: [pd, pd_eso]
samples: 10                      # gust amplitudes, each flown at every noise level, bandwidth and controller
seed: 9
dimensions:
  scenario.world.sensors.position.noise_sigma: {grid: [[0.0, 0.0, 0.0], [0.001, 0.001, 0.001],
                                                       [0.003, 0.003, 0.003], [0.01, 0.01, 0.01]]}   # m, per sample
  fc.observer.beta: {grid: [[50.0, 237.5, 850.0], [100.0, 950.0, 6800.0], [200.0, 3800.0, 54400.0],
                            [400.0, 15200.0, 435200.0]]}
  scenario.disturbance[0].amplitude: {uniform: [1.0, 6.0]}
