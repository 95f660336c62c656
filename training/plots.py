"""Loss curves of a training run (`python -m training.plots RUN [OUT.png]`)."""
from __future__ import annotations

import json
import sys
from pathlib import Path


def plot_history(run: Path, out: Path | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    history = json.loads((Path(run) / "history.json").read_text())
    motion = [h for h in history if h["model"] == "motion"]
    control = [h for h in history if h["model"] == "control"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    ax = axes[0]
    ax.plot([h["epoch"] for h in motion], [h["train"] for h in motion], label="training")
    if any(h.get("validation") is not None for h in motion):
        ax.plot([h["epoch"] for h in motion], [h["validation"] for h in motion], label="validation (held-out clips)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised outputs)")
    ax.set_yscale("log")
    ax.set_title("motion network (gating + mixture of experts)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax = axes[1]
    ax.plot(range(1, len(control) + 1), [h["train"] for h in control], color="tab:green", label="generator")
    ax.set_xlabel("control epoch")
    ax.set_ylabel("reconstruction + adversarial loss")
    ax.set_title("generative control model", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out = Path(out) if out else Path(run) / "loss_curves.png"
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print("usage: python -m training.plots RUN [OUT.png]", file=sys.stderr)
        raise SystemExit(2)
    print(plot_history(Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else None))
