"""AVPSMO-MPC for a four-wheel Mecanum base.

The numerical core (``model``, ``mpc``, ``observers``, ``compensation``,
``tracker``, ``reference``) imports only numpy, scipy and osqp; ROS adapters
live in ``mwmr_control.nodes``.
"""

__version__ = "0.2.0"
