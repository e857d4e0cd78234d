"""Strategy: tuning a player's strategy parameters by gradient through the planner (``tune``; built on
``ttjax.planning.gradients`` and ``ttjax.planning.soft_outcome``, reported with ``ttjax.experiments``' Wilson
intervals). See docs/gradients.md.
"""
