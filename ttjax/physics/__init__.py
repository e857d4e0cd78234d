"""Physics: the ball (flight, table bounce, racket contact, prediction with in-step events), the WAM's
kinematics and rigid-body dynamics, and the MuJoCo scene. The bottom layer: imports only ``ttjax.params``.

See docs/models.md and docs/robot.md.
"""
