"""Offline analysis of SBJ recordings and system identification, without ROS.

`analyze` reads a bag with rosbags (message types from the bag itself), recomputes the deviation
at every nominal impact, and reports statistics (paper Section V.A), amplitude steps, push
recovery, ball drops and the table service's latency, with plots of Figs. 4-6. `identify` fits
the model parameters the held-paddle swings can identify (Section II.B). numpy, rosbags and
matplotlib suffice for the analysis; sbj_model (casadi) is imported only for the nominal
trajectory and the identification.
"""

from __future__ import annotations

__version__ = '0.1.0'
