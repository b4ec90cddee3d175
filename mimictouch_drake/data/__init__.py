"""Data: raw sensor streams and the aligned demonstration dataset (HDF5), read and written safely.

  raw_streams.py      RawStreams: pose, tactile and audio at their native rates
  trajectory.py       Trajectory: one aligned demonstration, validated
  schema.py           the dataset's HDF5 schema, its constants and its error
  dataset.py          the public calls: read_dataset, append_trajectories, dataset_info, ...
  dataset_reading.py  reading: format, version and numbering checked, every trajectory validated
  dataset_writing.py  writing atomically, appending without losing what was there
  dataset_info.py     a dataset's summary without loading images or audio
  indexed_layout.py   frames and windows stored once, referenced by index
  sensor_files.py     tactile PNGs, a contact sheet, WAV and a spectrogram, for people to look at
"""
