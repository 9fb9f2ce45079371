"""Noise figure: the measurement-noise densities beside the Gaussian of equal variance."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from smfbench.figures.common import Drawn, _figure, _save, noise_pdf
from smfbench.sim.noise import NoiseModel


def _fig_noise_pdfs(channels: list[tuple[str, NoiseModel]], out: Path) -> Drawn | None:
    """channels: (panel label, measurement NoiseModel) per scenario; px component plotted."""
    channels = [(lab, m) for lab, m in channels if m.kind != "none" and m.bound[0] > 0]
    if not channels:
        return None
    n = len(channels)
    fig, axes = _figure(2, n, figsize=(4.6 * n, 6.4), squeeze=False)
    for j, (label, m) in enumerate(channels):
        b = float(m.bound[0])
        one = NoiseModel(m.kind, (b,), m.outlier_prob, tuple(m.outlier_scale))
        var = float(one.variance()[0])
        sd = math.sqrt(var)
        kl = one.kl_from_gaussian()
        reach = (float(m.outlier_scale[1]) + 1.0) * b if m.kind == "mixed" else 1.6 * b
        x = np.linspace(-max(reach, 4 * sd), max(reach, 4 * sd), 2001)
        pdf = noise_pdf(one, x)
        gauss = np.exp(-0.5 * x**2 / var) / math.sqrt(2 * math.pi * var)
        total_kl = m.kl_from_gaussian()
        n_comp = int(np.count_nonzero(m.b))
        for r, ax in enumerate(axes[:, j]):
            ax.plot(x, pdf, color="tab:purple", lw=1.8, label=f"{m.kind} noise, KL = {kl:.3f} nats")
            ax.plot(
                x,
                gauss,
                color="black",
                ls="--",
                lw=1.2,
                label=f"Gaussian of equal variance (σ = {100 * sd:.1f} cm)",
            )
            ax.axvline(-b, color="0.5", ls=":", lw=1.0)
            ax.axvline(b, color="0.5", ls=":", lw=1.0, label=f"bound ±b = ±{b:g} m")
            ax.set_xlabel("px measurement noise [m]")
            ax.grid(alpha=0.3)
            if r == 0:
                ax.set_ylabel("density [1/m]")
                ax.set_ylim(0, 1.6 * float(max(pdf.max(), gauss.max())))
                ax.set_title(
                    f"{label}: KL {total_kl:.3f} nats summed over {n_comp} components", fontsize=10
                )
                ax.legend(loc="upper right", fontsize=7)
            else:
                ax.set_yscale("log")
                ax.set_ylim(1e-3, 2.0 * float(max(pdf.max(), gauss.max())))
                ax.set_ylabel("density [1/m], log scale")
    fig.suptitle(
        "Measurement-noise PDF of the px component against the equal-variance Gaussian "
        "(legend: KL of this component; bottom row: log scale)"
    )
    return _save(fig, out / "noise_pdfs.png")


def _model_of(channel: dict, kind: str | None = None) -> NoiseModel:
    return NoiseModel(
        kind or channel.get("type", "gaussian"),
        tuple(channel["bound"]),
        float(channel.get("outlier_prob", 0.0)),
        tuple(channel.get("outlier_scale", (3.0, 5.0))),
    )
