"""The simulated GelSight-like tactile sensor.

  sensor.py     TactileSensor (LeafSystem) and TactileSensorConfig (the scenario's `tactile`)
  rendering.py  contact surfaces -> pressure and indentation maps -> shaded RGB image, with noise
  kernels.py    the renderer's per-pixel loops, compiled with numba
"""
