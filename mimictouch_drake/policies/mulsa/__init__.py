"""The MULSA baseline: the multimodal behaviour-cloning transformer the paper compares the kNN
policy with (section 4), on the kNN's own inputs (the network itself: learning/mulsa.py).

  inputs.py      MulsaInputs: observations normalized exactly as the kNN library's keys
  predictor.py   MulsaPredictor: network + normalization + action range; its file mulsa.pt
  training.py    TrainMulsa: a dataset's successful demos -> library keys -> a trained MULSA
  system.py      MulsaPolicy (LeafSystem) and MakeMulsaPolicy (the encoders feeding it)
"""
