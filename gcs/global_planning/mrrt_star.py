"""The seed paper's modified RRT* ("M-RRT*"): choose the parent, then rewire the neighbours.

Seed paper (Two-Stage Multi-UAV Planning), section III.A.1: "we add a step after choosing the
parent node for a new node, which is we will refresh all the parent nodes in the parent range,
to find if the new inserting node could provide them a shorter way to the starting node".
That step is the Rewire of Karaman & Frazzoli, "Sampling-based algorithms for optimal motion
planning", IJRR 2011, Algorithm 6 lines 12–15: for every node x_near within r_n of x_new,
if cost(x_new) + ‖x_new − x_near‖ < cost(x_near) and the segment is clear, x_near's parent
becomes x_new. Because we store costs, the new costs are then propagated to all descendants
(each recomputed as parent cost + edge length; see ``Tree.reparent``). So the paper's M-RRT*
is K&F's full RRT*, and the paper's baseline (``rrt_star.RRTStar``) is RRT* without Rewire.

Everything else (sampling, steering, radius, ChooseParent, goal connection, status codes,
parameters) is shared with the baseline in :mod:`gcs.global_planning.rrt_star`. The sample
sequence and the tree's *vertices* depend only on the seed and the node positions, never on
the parent structure, so for one seed both planners grow the same vertex set and differ only
in their edges (and M-RRT*'s costs are never higher, node by node).
"""

from __future__ import annotations

from typing import ClassVar

from gcs.global_planning.rrt_star import RRTStar


class MRRTStar(RRTStar):
    """The paper's M-RRT*: baseline RRT* plus rewiring of the near nodes through each new node."""

    name: ClassVar[str] = "mrrt_star"
    REWIRE: ClassVar[bool] = True


__all__ = ["MRRTStar"]
