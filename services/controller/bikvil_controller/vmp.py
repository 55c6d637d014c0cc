"""The task model's via-point movement primitives, evaluated by the one shared evaluator.

See :mod:`bikvil_shared.vmp` for the formula (the learner fits with the same one):
y(s) = h(s) + f(s), f the learned kernel shape, h the piecewise-linear interpolation of the anchors
(s_j, y_j − f(s_j)) through the goal (s = 0), every via point and the start (s = 1). Reproduction passes the
keypoint's current position as the start and the constraint's closest point as the goal.
"""
from __future__ import annotations

from bikvil_shared.vmp import VMPError, VMPEval

__all__ = ["VMPError", "VMPEval"]
