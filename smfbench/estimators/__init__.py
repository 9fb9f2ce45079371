"""State estimators with one interface: predict(u), update(y), centre and shape."""

from smfbench.estimators.base import Estimator
from smfbench.estimators.smf import SetMembershipFilter
from smfbench.estimators.ukf import UnscentedKalmanFilter

__all__ = ["Estimator", "SetMembershipFilter", "UnscentedKalmanFilter"]
