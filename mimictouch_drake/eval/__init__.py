"""Evaluation: closed-loop rollouts, offline metrics, ablations, the pipeline and its report.

  rollouts.py      Evaluate / EvaluateSettings: seeded rollouts on a backend, CSV, resume, replays
  offline.py       the paper's MSE of the kNN policy on noisy test sets
  ablation.py      the modality ablation: none / T / A / T+A
  shifts.py        the paper's Shift protocol in four directions, and the library it uses
  generalization.py  the paper's Table 2: eight columns, the true-pose scripted reference, table
  encoder_eval.py  nearest-neighbour retrieval of the contact phase from embeddings
  serial_plot.py   the paper's action-serial-number plot
  knn_trace.py     one kNN rollout traced tick by tick: neighbours, distances by input, frames
  pipeline.py      demos -> encoders -> library -> residual SAC -> closed loop, with report.md
  paper.py         the paper's experiments in one resumable run (pipeline, MULSA, sources, ablation,
                   generalization) and its report.md beside the paper's numbers
"""
