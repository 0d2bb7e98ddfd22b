"""A study run: from the StudySpec and its store to finished batches (the package imports nothing
itself, so that a command loads only what it uses).

- :mod:`.run`: the run's cost measured to size a new store's batches, the Dask cluster (a
  LocalCluster or an existing one), batches submitted and written, summaries, quiet close;
- :mod:`.plan`: a study file's load with its warnings and the dry run;
- :mod:`.adaptive`: ``monte_carlo.until``, the study grown until its intervals are narrow;
- :mod:`.labels`: how the grid and a run are named in printed lines;
- :mod:`.interrupt`: Ctrl-C, quiet; :mod:`.workerinit`: what a worker loads first."""
