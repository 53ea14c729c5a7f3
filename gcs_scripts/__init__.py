"""The ground-station side: the ``sitl`` command line, the MAVLink client, the runners, metrics and reports."""

#: The paper's five cases, in its order (``gcs_scripts/experiments/cases.yaml`` defines them; ``sitl paper --case``'s
#: choices).
PAPER_CASES = ("step", "helix", "yaw_gust", "z_gust", "helix_z_gust")
