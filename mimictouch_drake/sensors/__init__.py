"""The robot's sensors in simulation, each a Drake system with its rendering or synthesis beside it.

  tactile/     TactileSensor: the GelSight-like image of the gel pad, from hydroelastic contact
  microphone/  ContactMicrophone: the piezo at the base of the hole, synthesized from contacts

Their real counterparts (a GelSight Mini camera, a microphone input) are in `hardware/`, behind
the same station ports.
"""
