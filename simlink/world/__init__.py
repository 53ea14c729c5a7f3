"""The world around the rigid body: actuators, environment (disturbance, wind), contact (ground), sensors.

``simlink.world.pipeline.World`` is the one plant interface the plant process (``simlink.app``) and the
in-process runner (``gcs_scripts.experiments.inprocess``) share; ``simlink.world.config`` its schema and the named
worlds
(``simlink/worlds/*.yaml``). docs/world.md describes each model and its sources.
"""

from simlink.world.contact import apply_ground, ground_core

__all__ = ["apply_ground", "ground_core"]
