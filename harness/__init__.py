"""The harness that joins the companion and the software vehicle in one process.

The companion (``companion/``) is deployable and imports nothing of the
simulator; the software vehicle (``sim_vehicle/``) imports nothing of the
companion's executive, process or command line. This package joins them:
:mod:`harness.runner` runs the companion's mission executive over the
simulator's models (:class:`~harness.runner.SimBackend`), for batches,
benchmarks and tests; :mod:`harness.cli` is ``python -m harness batch``, a campaign of such missions
(:mod:`harness.sweep` its configurations, :mod:`harness.campaign` where its trials run: local
workers or a Dask cluster, :mod:`harness.results` its resumable results file);
:mod:`harness.up` (``python -m harness up``) flies one SITL loopback mission over MAVLink with
the processes of :mod:`harness.stack`, which :mod:`harness.sitl` shares.
"""
