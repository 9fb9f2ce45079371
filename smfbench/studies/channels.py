"""The filter study's noise channels for one noise type: the filter study and its preflight
checks both build them here."""

from __future__ import annotations

from smfbench.config import FilterConfig
from smfbench.sim.noise import NoiseModel, channel_model


def channels_for(cfg: FilterConfig, noise_type: str) -> tuple[NoiseModel, NoiseModel]:
    """Process and measurement noise of the configured bounds with the given type.

    The process channel takes `process_type` when set, else the same type.
    """
    p_type = cfg.process_type or noise_type
    dt = cfg.model.dt
    proc = channel_model(cfg.noise.process.model_copy(update={"type": p_type}), dt)
    meas = channel_model(cfg.noise.measurement.model_copy(update={"type": noise_type}), dt)
    return proc, meas
