"""The report of a study store and the tools that read stores.

- :mod:`.write`: ``railsweep report`` -- the report (HTML page, figures, CSV tables) by kind
  of study, from the store alone (:func:`.write.write_report`);
- :mod:`.data`: what a store holds, in words, and the tidy tables the sections draw;
- :mod:`.figures`: the figures (seaborn / matplotlib); :mod:`.page`: the HTML page
  (``templates/report.html.j2``); :mod:`.psd`: the PSD check's shared pieces;
- :mod:`.export`: ``railsweep export`` (CSV, NetCDF); :mod:`.diff`: ``railsweep diff``.

The package imports nothing itself, so that a tool loads only what it uses."""
