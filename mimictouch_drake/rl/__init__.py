"""Online residual RL: the insertion diagram as an environment, episodes in worker processes and
Stable-Baselines3's SAC (the paper's Algorithm 1). Above `simulation` in the dependency order
(it builds whole insertion diagrams), so not in `policies/`, which never imports the diagrams.

  env.py       ResidualEnv, the gymnasium environment (built once, reset re-initializes the context)
  collect.py   EnvSpec, EpisodeWorkers (one environment per worker process), RunEpisode
  noise.py     ColoredNoise, the training episodes' exploration noise (white or e.g. pink)
  training.py  TrainingConfig, TrainResidual (schedule, checkpoints, learning curve, resume),
               SaveResidual / LoadResidual (residual.pt)
"""
