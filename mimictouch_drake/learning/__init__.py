"""Learning code: the tactile and audio representations and the action metric (torch only).

  byol.py        BYOL for GelSight tactile images (section 3.2)
  byol_a.py      BYOL-A for contact-microphone audio
  encoders.py    Encoders: the trained (or random) tactile and audio encoders as one object
  training.py    train_encoders: both encoders on a dataset, resumably, with checkpoints
  action_mse.py  the paper's action MSE
  mulsa.py       the MULSA baseline's network (tokens, self-attention, MLP head) and its file
  mulsa_config.py    MulsaConfig: its settings and their defaults (no torch)
  mulsa_training.py  train_mulsa: that network on precomputed inputs, resumably
  neighbours.py  nearest rows and randomized principal directions (numpy), shared by kNN and eval

Nothing here imports Drake: it can be used, tested and trained without it. The Drake systems
that run the encoders in a diagram are `systems/tactile_encoder.py` and `systems/audio_encoder.py`.
"""
