"""Bring-up of the SBJ graph: parameter files, launch files, the demo."""
