"""Reproduction study of Wonohadidjojo et al. 2013 (``scripts/reproduce_paper.sh``, docs/paper.md).

ROS-free: every episode is ``ehas_pso_tuner.episode`` (``run_episode`` for traces,
``run_episode_batch`` / ``fitness.BatchEvaluator`` for many at once), every optimiser run is
``ehas_pso_tuner.apso`` or the library CMA-ES on the same evaluator. Modules: ``config`` (what
a run covers), ``sweep`` (gain sets, X0 sweep, the paper-like search), ``solvers`` (coarse
fixed-step integrators), ``optimisers`` (robust tuning, optimiser comparison), ``figures``,
``report`` (docs/paper.md), ``run`` (the command line).
"""
