"""Plots of a clip analysis for `courtside analyze --plot` (matplotlib, off-screen)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from addon.core.contacts import CONTACT_BONES


def plot_analysis(analysis, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    clip = analysis.clip
    t = np.arange(clip.frames) / clip.fps
    ph = analysis.phases
    bones = len(CONTACT_BONES)
    fig, axes = plt.subplots(bones + 1, 1, figsize=(12, 2.0 * (bones + 1)), sharex=True)
    for b, ax in enumerate(axes[:bones]):
        ax.fill_between(t, 0, analysis.contacts[:, b], step="mid", color="0.85", label="contact")
        if ph is None:  # a clip too short for local phases: its contacts alone
            ax.set_ylabel(CONTACT_BONES[b].replace("_", " "))
            ax.set_title(f"{CONTACT_BONES[b]}: no phases ({analysis.phases_missing})", fontsize=9, loc="left")
            continue
        ax.plot(t, 0.5 + 0.5 * np.clip(ph.filtered[:, b], -1, 1) / max(np.abs(ph.filtered[:, b]).max(), 1e-9),
                color="tab:blue", lw=1, label="filtered signal")
        ax.plot(t, ph.phase[:, b], color="tab:orange", lw=1, label="phase (cycles)")
        amp = ph.amplitude[:, b]
        ax.plot(t, amp / max(amp.max(), 1e-9), color="tab:green", lw=1, ls="--", label="amplitude (scaled)")
        freq = np.nanmedian(ph.frequency[:, b]) if np.any(amp > 0) else 0.0
        ax.set_ylabel(CONTACT_BONES[b].replace("_", " "))
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{CONTACT_BONES[b]}: median phase frequency {freq:.2f} Hz", fontsize=9, loc="left")
        if b == 0:
            ax.legend(loc="upper right", fontsize=7, ncol=4)
    ax = axes[-1]
    height = analysis.points.height
    ax.plot(t, height(analysis.points.palms[:, 0]), color="tab:blue", label="left palm")
    ax.plot(t, height(analysis.points.palms[:, 1]), color="tab:red", label="right palm")
    if analysis.ball is not None:
        ax.plot(t, height(analysis.ball), color="black", label="ball centre")
    ax.set_ylabel("height (m)")
    ax.set_xlabel("seconds")
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    ax.set_title(f"ball ({clip.ball_source if analysis.ball_solution is None else 'reconstructed'}) "
                 "against the hands", fontsize=9, loc="left")
    fig.suptitle(f"{clip.name}: contacts, filtered contact signal and local phase per bone", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
