"""Estimation: the ball's state (EKF and smoother) and the model's parameters from recorded trials
(least squares on the flight model, or through closed-loop rollouts of the simulator).

* ``ekf``: the filter, smoother and the per-trial initial fit;
* ``sysid``: ``fit`` (``ttjax.fit``), the one entry of both engines, and the direct forward model;
* ``rollout``: the simulator's own stepping as the forward model (``fit(engine="rollout")``);
* ``parameters``: the estimated globals, the models' sets and their names (from ``ttjax.params.PARAMETERS``);
* ``problem``: the solver configuration, racket columns, strikes and initial states both engines share;
* ``report``: ``FitResult``, standard errors and identifiability flags;
* ``track``: the racket at the simulator's ticks; ``synthetic`` and ``record``: trials with known parameters.

The solver itself is ``ttjax.optim.least_squares``. See docs/estimation.md.
"""
