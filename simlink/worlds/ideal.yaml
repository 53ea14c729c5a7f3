# The ideal world (the default): exact measurements, instant motors, still air, the plant exactly fc's model.
# Every key at its default (simlink/world/config.py); the paper's results are flown here.
seed: 0
