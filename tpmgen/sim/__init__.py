"""Closed-loop simulation of the paper's experiments (section 6): the loop, its metrics,
figures, robustness sweeps and the ``simulate`` / ``robustness`` commands.
docs/simulation.md describes the loop, its timing and the metrics."""

# Which implementation runs the controller and the plant in a closed loop.
BACKENDS = ("reference", "firmware")
