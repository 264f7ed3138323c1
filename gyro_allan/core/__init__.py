"""Numerical core: Allan deviation, noise model and fit, simulator, ARMA baseline.

Nothing under this package imports rclpy.
"""
