"""The demos' scenes: for each, its ``Case`` (the physical parameters a user sets with
``--set case.X=...``; presets as data), ``build_scene(case, quick)`` and ``simulate(scene,
run, ...)``, the run with its diagnostics, returning the summary. The demos in ``demos/`` tell
the story, draw the figures and check the result; ``coupling.reference_scenes`` holds the
smaller scenes the tests and benchmarks measure."""
