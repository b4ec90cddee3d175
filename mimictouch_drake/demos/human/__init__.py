"""The simulated human demonstrator (MimicTouch section 3.1): a person inserting a held peg by feel,
recorded as the paper records people (tracking camera, GelSight on the fingertip, microphone).

  recording.py        collect_human_demo, process_human_demo: one demo, from the run to a Trajectory
  episode.py          HumanDemoEpisode: one demonstration run until done or given up
  station.py          the demonstration diagram: a floating fingertip "hand" holding the peg
  demonstrator.py     HumanDemonstrator (LeafSystem): the person, one control step at a time
  strategy.py         the insertion strategy: approach, find the rim, align, insert
  style.py            how one demo goes: nominal, sub-optimal, or a failure
  config.py           HumanDemoConfig: grip, arm impedance, sight, manner, mix of demo kinds
  sight.py            what the person sees of a point, with the errors of looking
  peg_geometry.py     where the person imagines the peg's bottom from the fingertip pose
  camera_tracking.py  the tracking camera's view of the fingertip
"""
