"""Estimation: the ball's state (EKF and smoother) and the model's parameters from recorded trials
(least squares on the flight model, or through closed-loop rollouts of the simulator).

See docs/estimation.md.
"""
