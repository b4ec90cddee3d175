"""Demonstrations: collecting them (the simulated human, the teleoperation baselines) and turning
recordings into aligned 15 Hz trajectories.

  human/              the simulated human demonstrator (see its __init__)
  teleop.py           the teleoperation baselines with the robot in the loop (SpaceMouse, hand guiding)
  teleop_operator.py  TeleopOperator (LeafSystem): the person at the SpaceMouse or guiding the arm
  collect.py          Collect, CollectPaperSets: n demos from a source into a dataset, with throughput
  ingest.py           real recordings (video, GelSight frames, WAV) -> trajectories
  aruco.py            fingertip tracking with an ArUco marker
  calibration.py      hand-eye calibration of the data-collection rig
  filtering.py        IQR outliers, median filter and low-pass of tracked poses
  alignment.py        the raw streams onto the 15 Hz policy grid (0.5 s audio windows)

Modules are imported directly (``from mimictouch_drake.demos.alignment import make_trajectory``);
this package imports nothing itself, so loading one never pulls in OpenCV or Drake for the others.
"""
