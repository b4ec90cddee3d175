"""The sim-as-hardware bench: the simulated station behind the Franka drivers' LCM protocol, so
the hardware station (`hardware/`) can be driven end to end without a robot.

  sim_driver.py        MakeSimDriver, PrimeSimDriver, RunSimDriver (`mimictouch sim-driver`)
  sim_panda_driver.py  SimPandaDriver: the Franka driver's side of the protocol, on the plant
  sensor_tap.py        SensorTap: the simulated frames and audio into the bench's queues
  episode.py           BenchDiagram (sim driver + hardware station + controller), BenchEpisode

It sits outside `hardware/` because it builds the simulated station, which itself can build the
hardware station: the two folders would otherwise import each other.
"""
