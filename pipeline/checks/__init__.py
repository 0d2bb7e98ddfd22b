"""Checks a user runs without a study: ``railsweep irregularity`` (:mod:`.irregularity`, sampled
profiles against their PSD), ``railsweep track`` (:mod:`.track`, the track under a static and a
harmonic load) and ``railsweep stability`` (:mod:`.stability`, the linear critical speed).

The package imports nothing itself, so that a command loads only what it uses."""
