"""The players of [K18] and [M11]: each builds a strike problem for ``ttjax.optim.constrained`` (or solves it in closed
form, for the VHP player) from a predicted incoming ball.

* ``focused``: the Focused Player, [K18] eqs. (18–21, 30–35).
* ``defensive``: the Defensive Player, [K18] eqs. (41–58).
* ``common``: what both share — the strike problem's data, the decision vector, the initial guess.
"""
