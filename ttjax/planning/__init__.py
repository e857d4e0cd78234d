"""Strike planning: requests, plans and their statuses, the player interface (``types``); the strike/return
polynomials (``trajectory``), their joint limits (``limits``) and [M11]'s quintics (``quintic``); the desired
racket quantities, IK, the players (Focused, Defensive, VHP, hold), the per-ball pipeline of the optimising
players, the registry and batched planner (``planner``), warm starts and the independent execution check
(``verify``). Built on ``ttjax.physics`` and ``ttjax.optim``.

See docs/players.md.
"""
