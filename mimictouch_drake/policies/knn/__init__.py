"""The offline kNN policy: the demonstration library and its nearest-neighbour action.

  library.py     DemoLibrary: keys from trajectories and encoders, softmax-weighted kNN prediction
  keys.py        the keys: pose features, the three inputs' weights, their normalization
  distances.py   the weighted distance, and the numpy search over every key
  search.py      the same exact search with faiss, for large libraries
  validation.py  k by leave-one-trajectory-out validation MSE
  file.py        the library's .npz file, written atomically, validated on load
  system.py      KnnPolicy (LeafSystem) and MakeKnnPolicy (the encoders feeding it, as a Diagram)
"""
