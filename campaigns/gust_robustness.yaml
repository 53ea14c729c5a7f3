# Gust robustness: where does PD alone hold, and how much does the ESO buy, under a vertical gust of random
# strength and onset on a vehicle whose true mass is not the one the controller's model holds?
#   sitl campaign run campaigns/gust_robustness.yaml --out results/gust_robustness
#   sitl campaign report results/gust_robustness
name: gust_robustness
description: z gust amplitude x onset x plant mass (controller model stays 1.06 kg), PD vs PD+ESO
case: z_gust                     # hover at (5, 5, 10) after the climb; a pulse in z (gcs_scripts/cases.yaml)
controllers: [pd, pd_eso]
samples: 250                     # each sample flown by both controllers (the same gust and mass: paired)
seed: 2026
fixed:
  scenario.disturbance[0].end_s: 9.5     # the gust lasts from its onset to 9.5 s
dimensions:
  scenario.disturbance[0].amplitude: {uniform: [0.5, 8.0]}            # m/s^2 (the paper's: 3)
  scenario.disturbance[0].start_s: {uniform: [3.0, 7.0]}              # onset, s of case time (the paper's: 5)
  sim.vehicle.mass_kg: {normal: [1.06, 0.15], low: 0.7, high: 1.5}    # the true mass; fc.model.mass_kg = 1.06
