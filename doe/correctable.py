r"""Test poses that compensation can correct: within the joint limits, away from singularities.

.. math::
    q^{\min} \le q_0 \le q^{\max}, \qquad
    \sigma_{r}(J(q_0)) / \sigma_1(J(q_0)) \ge \epsilon

with :math:`J` the task Jacobian (TCP position, and orientation for a robot
that can set it) and :math:`r` its generic rank. rho0 predicts the error left
after compensating the test pose, so a test pose that ``identify compensate``
would reject has no rho0: ``doe design`` and ``doe evaluate`` reject it the
same way, with the same message.
"""

import numpy as np

from model.errors import UserError

__all__ = ["check_test_poses"]


def check_test_poses(robot, test_poses):
    """Raise ``UserError("test pose k: ...")`` unless every test pose can be compensated.

    The nominal robot compensates its own targets (zero deviations), with the
    limit and singularity checks of :func:`identify.compensate.compensate`.

    Parameters
    ----------
    robot : model.Robot
        Nominal robot.
    test_poses : array, shape (K0, n_joints), [deg or mm]

    Returns
    -------
    position_only : bool
        True when the robot cannot set the tool orientation (generic rank of the
        6-D task Jacobian below 6): the test poses are checked for the TCP alone.

    Raises
    ------
    UserError
        Naming the first test pose (1-based) outside the joint limits or near a singularity.
    """
    from identify.compensate import CalibratedModel, TargetError, compensate, generic_rank

    q0 = robot.check_joints(test_poses)
    position_only = generic_rank(robot, False) < 6
    nominal = CalibratedModel(robot, np.zeros(len(robot.parameter_names)), robot.tool_points)
    try:
        compensate(nominal, q0, position_only=position_only)
    except TargetError as e:
        raise UserError(f"test pose {e.row + 1}: {e.message}") from None
    return position_only
