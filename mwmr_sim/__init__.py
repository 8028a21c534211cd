"""Simulated Mecanum plant, scenarios, batch experiments, MCAP tools.

``plant``, ``disturbance``, ``scenario``, ``batch``, ``metrics`` and ``plots``
are pure Python + numpy; ROS nodes live in ``mwmr_sim.nodes``, command-line
tools in ``mwmr_sim.tools``.
"""
