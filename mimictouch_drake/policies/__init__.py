"""The policies the controller runs: each a Drake system with an `X_WE` input and an `action`
output (a 6D delta pose at the policy rate, see `actions.py`).

  scripted.py    ScriptedInsertion: approach, descend, insert, guided by pose only
  open_loop.py   OpenLoopPolicy: replays one demonstration's actions (the paper's open-loop baseline)
  knn/           the offline kNN policy (VINN as MimicTouch extends it): library, search, system
  mulsa/         the MULSA baseline: a behaviour-cloning transformer on the kNN's inputs
  residual/      the residual policy learned online with SAC on top of the kNN policy (its
                 environment and training, which build whole diagrams, are in mimictouch_drake/rl)
  factory.py     PolicySpec (what a rollout worker needs) -> a policy system; LoadEncoders
"""
