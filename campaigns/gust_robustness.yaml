# Gust robustness: where does PD alone hold, and how much does the ESO buy, under a vertical gust of random
# strength and onset on a vehicle whose true mass is not the one the controller's model holds (the world's
# model mismatch: the plant's mass is mass_scale times the 1.06 kg of fc's model)?
#   sitl campaign run campaigns/gust_robustness.yaml --out results/gust_robustness
#   sitl campaign report results/gust_robustness
name: gust_robustness
description: z gust amplitude x onset x true mass / model mass, PD vs PD+ESO
case: z_gust                     # hover at (5, 5, 10) after the climb; a pulse in z (gcs_scripts/experiments/cases.yaml)
controllers: [pd, pd_eso]
samples: 250                     # each sample flown by both controllers (the same gust and mass: paired)
seed: 2026
fixed:
  scenario.disturbance[0].end_s: 9.5     # the gust lasts from its onset to 9.5 s
dimensions:
  scenario.disturbance[0].amplitude: {uniform: [0.5, 8.0]}            # m/s^2 (the paper's: 3)
  scenario.disturbance[0].start_s: {uniform: [3.0, 7.0]}              # onset, s of case time (the paper's: 5)
  scenario.world.mismatch.mass_scale: {normal: [1.0, 0.15], low: 0.7, high: 1.4}   # true mass / fc's model mass
