"""smfbench: Monte Carlo benchmark of SMF-MPC vs UKF-MPC vs R-MPC under bounded noise."""

from smfbench import arithmetic as _arithmetic

# before anything loads numpy: every process computes with the portable arithmetic
# (smfbench/arithmetic.py: the same bits on every x86-64-v3 processor)
ARITHMETIC = _arithmetic.choose()

__version__ = "0.1.0"
