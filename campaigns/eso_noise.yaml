# Where does the ESO stop helping? The observer's bandwidth swept against PD alone, under a z gust of random
# strength. The observer bandwidth is swept as a time scaling of Table 3's fal-ESO gains by k:
# beta = (100 k, 950 k^2, 6800 k^3) (k = 0.5, 1, 2, 4): each doubling halves the observer's time constants.
# Sensor noise: this stack's measurements are exact on main today (no sensor model yet), so the noise axis is
# the bandwidth's cost that is not swept here; the dimension to add is the world's position-noise key once the
# sensor models land.
#   sitl campaign run campaigns/eso_noise.yaml --out results/eso_noise
#   sitl campaign report results/eso_noise --heatmap fc.observer.beta,scenario.disturbance[0].amplitude
name: eso_noise
description: ESO bandwidth (fal gains time-scaled by k) x gust amplitude x controller (PD, PD+ESO)
case: z_gust
controllers: [pd, pd_eso]
samples: 40
seed: 9
dimensions:
  fc.observer.beta: {grid: [[50.0, 237.5, 850.0], [100.0, 950.0, 6800.0], [200.0, 3800.0, 54400.0],
                            [400.0, 15200.0, 435200.0]]}
  scenario.disturbance[0].amplitude: {uniform: [1.0, 6.0]}
