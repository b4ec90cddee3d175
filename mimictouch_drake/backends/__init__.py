"""Where episodes run: worker processes on this machine, or Ray actors on a cluster. Below `eval/`
and `rl/` in the dependency order (they hand it their functions; it imports neither).

  backend.py       Backend and WorkerPool (the contract), what every worker sets up first
  factory.py       MakeBackend: the backend --backend and --ray_address name
  local.py         LocalBackend: worker processes forked from a fork server (or this process)
  ray_cluster.py   RayBackend: Ray actors, a local Ray instance or a running cluster
  shipping.py      files sent to the workers as bytes (a remote node may not have the path)
"""
