"""The SafeNav study: a MuJoCo wheeled base in generated homes, its planners and shipped policies, the
margin calibration, ``safedec eval`` (the experiment grid, its runner, plots and videos).

It imports the library (:mod:`safedec_env`) and is never imported by it: ``import safedec_env``
registers ``SafeNav-v0`` by an entry-point string, and ``safedec eval`` imports this package when it
runs. Importing this package itself imports nothing heavy; import its modules as needed:
:mod:`~safedec_env.nav.envs` (the scene), :mod:`~safedec_env.nav.policies`,
:mod:`~safedec_env.nav.eval`, :mod:`~safedec_env.nav.runner`, :mod:`~safedec_env.nav.plots`,
:mod:`~safedec_env.nav.videos`.
"""
