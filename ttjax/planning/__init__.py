"""Strike planning: plans and their statuses, the strike/return polynomials, the desired racket
quantities, IK, the players (Focused, Defensive, VHP), the batched planner, warm starts and the
independent execution check (``verify``). Built on ``ttjax.physics`` and ``ttjax.optim``.

See docs/players.md.
"""
