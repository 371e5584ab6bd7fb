"""Simulator of the SBJ: plant, ball, sensors and pushes."""
