"""IK solvers: a mink reference solver and a batched NumPy Levenberg-Marquardt solver.

Both minimise the objective documented in :mod:`stages.ik.problem` over one
:class:`IKProblem` (a MuJoCo model, the hinge/slide joints to optimise and the tip points).
"""

from stages.ik.batched import solve_batched
from stages.ik.kinematics import Kinematics, forward_kinematics, forward_points, point_jacobians
from stages.ik.mink_solver import solve_mink
from stages.ik.problem import IKProblem, IKProblemError, IKResult, TipTarget

__all__ = [
    "IKProblem",
    "IKProblemError",
    "IKResult",
    "Kinematics",
    "TipTarget",
    "forward_kinematics",
    "forward_points",
    "point_jacobians",
    "solve_batched",
    "solve_mink",
]
