"""smfbench: Monte Carlo benchmark of SMF-MPC vs UKF-MPC vs R-MPC under bounded noise."""

__version__ = "0.1.0"
