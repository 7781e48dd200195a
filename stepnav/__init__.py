"""The StepNav policy, its baselines, the Navigator loop and the RobotBase protocol.

This package never imports mujoco: the robot runs it without a simulator.
"""
