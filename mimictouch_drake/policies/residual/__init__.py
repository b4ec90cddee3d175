"""The residual policy (the paper's section 3.4): a small correction a_r on top of the frozen
offline policy's a_o, learned online with SAC.

  system.py       ResidualPolicy, the LeafSystem in the controller (and, without an actor, the RL
                  environment's action port); MakeResidualWithEncoders for a base without encoders
  actor.py        ResidualActor, the torch MLP (SB3 SAC actor layout, zero-initialized last layer)
                  and the scaling to the paper's limits (+/-1.5 mm, +/-3 degrees)
  observation.py  ObservationNormalizer: y_T, y_A, pose features, a_o, a_prev as one vector,
                  normalized as the kNN library normalizes its keys
  reward.py       the reward terms (KL, distance, orientation, blocking, slip), one function each

The environment and the training, which need the whole insertion diagram, are in
`mimictouch_drake.rl` (env, collect, training).
"""
