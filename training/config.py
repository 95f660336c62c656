"""The training configuration: one plain dataclass, printed at start and saved with the run.

Defaults are the reference numbers (lmp.md sections 7 and 8). No torch here, so the command line
can build its parser without importing torch.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from addon.core.train_presets import PRESET_HELP, PRESETS

ARCHITECTURES = ("lmp", "mann", "pfnn", "mlp")  # = addon.core.runtime.gating.ARCHITECTURES (no import: no numpy here)


@dataclass
class TrainConfig:
    dataset: str = ""  # the npz written by training.data.save_dataset
    out: str = "runs/courtside"  # run folder: config.json, checkpoint.pt, history.json, model.npz
    # what blends the experts (addon/core/runtime/gating.py): lmp = gating network on the local
    # phases; baselines: mann = gating network on foot contacts + trajectory velocity, pfnn = one
    # global phase, Catmull-Rom over 4 experts, mlp = one expert
    architecture: str = "lmp"
    # motion network: gating (phases -> 128 -> 128 -> K) and K experts (input -> 512 -> 512 -> output)
    experts: int = 8
    hidden: tuple = (512, 512)
    gating_hidden: tuple = (128, 128)
    dropout: float = 0.3  # the reference keeps 70 %: drop 30 % on the input and after each hidden layer
    # AdamWR: cosine warm restarts Te = 10 epochs, Tmult = 2 (10 + 20 + 40 = 70 epochs)
    epochs: int = 70
    batch_size: int = 32  # sequences per optimiser step, over all processes together
    lr: float = 1e-4
    weight_decay: float = 2.5e-3  # scaled by 1 / sqrt(batches per epoch * Te), decayed with the lr
    restart_period: int = 10
    restart_mult: int = 2
    teacher_forcing: float = 0.5  # probability that a frame's phases come from the previous prediction
    # draw sequences of a rare kind (an action label, a sharp turn: training/balance.py) as if that
    # kind made up about this share of an epoch; 0 = every sequence once (the reference)
    balance_share: float = 0.0
    # generative control model (autoencoder + discriminator on the 221 control values)
    control_epochs: int = 10
    control_hidden: int = 256
    control_latent: int = 110
    control_disc_hidden: tuple = (128, 64, 32)
    control_dropout: float = 0.3
    control_lr: float = 1e-4
    control_weight_decay: float = 1e-4
    control_batch_size: int = 40
    control_adversarial: float = 1.0  # weight of the adversarial BCE in the generator loss
    # run
    seed: int = 0
    device: str = "cpu"  # "cpu" or "cuda" (each torchrun process takes the GPU of its local rank)
    threads: int = 0  # torch CPU threads per process, 0 = torch's default
    float16: bool = False  # store the exported bundle's weights as float16
    log_every: int = 0  # also print a plain line every N steps (0 = only the progress bar)
    progress: bool = True  # tqdm progress bars (rank 0)
    progress_json: bool = False  # one JSON object per line on stdout (start, step, epoch, done, error), no bars

    def __post_init__(self):
        self.hidden = tuple(int(h) for h in self.hidden)
        self.gating_hidden = tuple(int(h) for h in self.gating_hidden)
        self.control_disc_hidden = tuple(int(h) for h in self.control_disc_hidden)

    # -- checks --------------------------------------------------------------------------------
    def problems(self) -> list[str]:
        out = []
        if not self.dataset:
            out.append("no dataset given")
        if self.epochs < 0 or self.control_epochs < 0:
            out.append("epochs must be >= 0")
        if self.batch_size < 1 or self.control_batch_size < 1 or self.experts < 1:
            out.append("batch sizes and experts must be >= 1")
        if not 0.0 <= self.dropout < 1.0 or not 0.0 <= self.control_dropout < 1.0:
            out.append("dropout must be in [0, 1)")
        if not 0.0 <= self.teacher_forcing <= 1.0:
            out.append("teacher_forcing must be in [0, 1]")
        if not 0.0 <= self.balance_share <= 0.5:
            out.append("balance_share must be in [0, 0.5]")
        if self.device not in ("cpu", "cuda"):
            out.append("device must be 'cpu' or 'cuda'")
        if self.restart_period < 1 or self.restart_mult < 1:
            out.append("restart_period and restart_mult must be >= 1")
        if self.architecture not in ARCHITECTURES:
            out.append(f"architecture must be one of {', '.join(ARCHITECTURES)} (it is {self.architecture!r})")
        return out

    def restart_ends(self) -> list[int]:
        """Epochs at which a cosine cycle ends (10, 30, 70, 150 ... with the defaults)."""
        ends, period, end = [], self.restart_period, 0
        while end < max(self.epochs, 1):
            end += period
            ends.append(end)
            period *= self.restart_mult
        return ends

    # -- (de)serialisation ------------------------------------------------------------------------
    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_preset(cls, name: str, **overrides) -> "TrainConfig":
        """A preset's settings (addon/core/train_presets.py: quick, default, full), then `overrides`."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r} (one of {', '.join(PRESETS)})")
        return cls.from_json({**PRESETS[name], **overrides})

    @classmethod
    def from_json(cls, data: dict) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown configuration keys: {', '.join(unknown)}")
        return cls(**data)

    def describe(self) -> str:
        return "\n".join(f"  {k:<20} {v}" for k, v in self.to_json().items())

    def checkpoint_settings(self) -> dict:
        """The settings a checkpoint must share with the run that resumes it."""
        keys = ("architecture", "experts", "hidden", "gating_hidden", "control_hidden", "control_latent", "control_disc_hidden",
                "batch_size", "control_batch_size", "epochs", "control_epochs", "restart_period", "restart_mult",
                "seed", "balance_share")
        data = self.to_json()
        return {k: data[k] for k in keys}


# -- the command line (shared by `python -m training` and `courtside train`) -------------------------

def _sizes(text: str) -> tuple:
    return tuple(int(s) for s in text.replace("x", ",").split(",") if s)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    parser.add_argument("dataset", nargs="?", help="dataset npz (from the dataset builder)")
    parser.add_argument("--library", nargs="+", metavar="PATH",
                        help="build the dataset from these mocap files / folders first (into RUN/dataset.npz)")
    parser.add_argument("--sidecar-dir", metavar="DIR", help="where the clips' sidecars are (default: next to them)")
    parser.add_argument("--validation-clips", nargs="+", metavar="NAME", help="clips held out for validation")
    parser.add_argument("--drop-ball-gaps", action="store_true",
                        help="leave out of training the sequences where the ball track has a gap (unknown "
                             "between known frames) instead of teaching 'no ball' there")
    parser.add_argument("--mask-ball-gaps", action="store_true",
                        help="keep the rows where the ball track has a gap but leave their ball targets (the "
                             "ball, the hands' contacts and phases, the dribble pivot) out of the loss")
    parser.add_argument("--out", default=d.out, help=f"run folder (default {d.out})")
    parser.add_argument("--config", type=Path, help="JSON file of TrainConfig fields (flags override it)")
    parser.add_argument("--preset", choices=tuple(PRESETS),
                        help="settings to start from (--config and flags override them): "
                             + "; ".join(f"{k}: {v}" for k, v in PRESET_HELP.items()))
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--device", choices=("cpu", "cuda"), help="cpu (default) or cuda")
    parser.add_argument("--architecture", choices=ARCHITECTURES,
                        help="lmp (default: gating on the local phases) or a baseline: mann (gating on foot contacts "
                             "+ trajectory velocity), pfnn (one global phase, 4 Catmull-Rom experts), mlp (one expert)")
    parser.add_argument("--epochs", type=int, help=f"motion network epochs (default {d.epochs} = 10+20+40)")
    parser.add_argument("--control-epochs", type=int, help=f"control model epochs (default {d.control_epochs})")
    parser.add_argument("--batch-size", type=int, help=f"sequences per step (default {d.batch_size})")
    parser.add_argument("--lr", type=float, help=f"learning rate (default {d.lr})")
    parser.add_argument("--experts", type=int, help=f"experts (default {d.experts})")
    parser.add_argument("--hidden", type=_sizes, help="motion hidden sizes, e.g. 512,512")
    parser.add_argument("--gating-hidden", type=_sizes, help="gating hidden sizes, e.g. 128,128")
    parser.add_argument("--dropout", type=float, help=f"dropout probability (default {d.dropout})")
    parser.add_argument("--balance-share", type=float,
                        help="draw rare motion (held ball, shots, sharp turns) as if it were about this share of an "
                             f"epoch, 0..0.5 (default {d.balance_share}: every sequence once)")
    parser.add_argument("--teacher-forcing", type=float, help=f"phase feedback probability (default {d.teacher_forcing})")
    parser.add_argument("--seed", type=int, help=f"random seed (default {d.seed})")
    parser.add_argument("--threads", type=int, help="torch CPU threads per process (default: torch's)")
    parser.add_argument("--float16", action="store_true", default=None, help="store the bundle in float16")
    parser.add_argument("--no-float16", dest="float16", action="store_false",
                        help="store the bundle in float32 (over a preset's float16)")
    parser.add_argument("--log-every", type=int, help="print a line every N steps")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument("--progress-json", action="store_true",
                        help="machine-readable progress: one JSON object per line on stdout, no progress bars")


def config_from_args(args) -> TrainConfig:
    preset = getattr(args, "preset", None)
    data = {k: list(v) if isinstance(v, tuple) else v for k, v in PRESETS[preset].items()} if preset else {}
    saved = Path(args.out) / "config.json"
    if getattr(args, "resume", False) and not getattr(args, "config", None) and saved.is_file():
        args.config = saved  # resume with the run's own configuration
    if getattr(args, "config", None):
        try:
            data.update(json.loads(Path(args.config).read_text(encoding="utf-8")))
        except (OSError, ValueError) as exc:
            raise ValueError(f"{args.config}: cannot read the configuration ({exc})") from None
    flags = {"dataset": args.dataset, "device": args.device, "architecture": getattr(args, "architecture", None),
             "epochs": args.epochs, "control_epochs": args.control_epochs, "batch_size": args.batch_size, "lr": args.lr,
             "experts": args.experts, "hidden": args.hidden, "gating_hidden": args.gating_hidden,
             "dropout": args.dropout, "teacher_forcing": args.teacher_forcing, "seed": args.seed,
             "balance_share": getattr(args, "balance_share", None),
             "threads": args.threads, "float16": args.float16, "log_every": args.log_every}
    data.update({k: v for k, v in flags.items() if v is not None})
    if args.out != TrainConfig.out or "out" not in data:
        data["out"] = args.out
    if args.no_progress:
        data["progress"] = False
    # how this process reports, not a setting of the run: a resumed run follows its own flag
    data["progress_json"] = bool(getattr(args, "progress_json", False))
    return TrainConfig.from_json(data)
