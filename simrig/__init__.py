"""rigbus simrig: the Drillbotics lab rig (and the Article 3 full-scale plant) in software, on a CAN bus."""

__version__ = "0.1.0"
