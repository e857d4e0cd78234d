"""The players of [K18] and [M11]; ``ttjax.planning.planner.get_player`` names them (``ttjax.planning.types.Player``).

* ``focused``: the Focused Player, [K18] eqs. (18–21, 30–35) — its problem for ``ttjax.optim.constrained``;
* ``defensive``: the Defensive Player, [K18] eqs. (41–58) — its problem;
  both are solved by the pipeline of ``ttjax.planning.pipeline`` on the data of ``ttjax.planning.strike``;
* ``vhp``: the virtual-hitting-plane player of [M11] §IV, in closed form; ``vhp_stages``: [M11]'s four-stage
  quintic movement through its hitting state (for comparison, not executed);
* ``hold``: the arm stays where it is (tests; the closed loop's plan before its first one).
"""
