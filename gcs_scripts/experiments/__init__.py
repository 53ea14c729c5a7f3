"""The experiments: the case book, trajectories, the in-process runner, `sitl paper`, metrics, reports, `sitl
analyze`, campaigns."""
