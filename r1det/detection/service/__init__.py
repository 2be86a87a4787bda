"""The detector's behaviour behind ``r1det module detector``, without Zenoh: ``service`` (routes inputs,
commands and the worker), ``states`` (``fsm/detector.toml``), ``commands`` (their form and help),
``teaching_session`` and ``teaching`` (blob boxes paired with frames), ``refinement`` (frames offered,
annotations in), ``persistence`` and ``store`` (the files)."""
