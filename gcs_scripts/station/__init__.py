"""The ground station: the MAVLink client and its receive path, missions, `sitl up`, recording, the pytest plugin,
live Foxglove."""
