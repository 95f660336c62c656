"""Training: the motion model (with phase teacher forcing), then the generative control model.

    train(TrainConfig(dataset="data.npz", out="runs/a"))            one process, CPU or one GPU
    torchrun --nproc-per-node 2 -m training data.npz --out runs/a    DistributedDataParallel

One run is `epochs` motion epochs followed by `control_epochs` control-model epochs. After every
epoch the whole state (models, optimisers, schedulers, RNG, epoch, step, history) is written
atomically to `<out>/checkpoint.pt`, the one before kept as `checkpoint.previous.pt`; `--resume`
continues from the newest, or from the previous one (saying so) when the newest is unreadable.
Every random draw of an epoch comes from seeds derived from (seed, epoch, rank), so a run killed at
any moment and resumed ends with the same steps and, on CPU, the same weights as a run that was
never interrupted. The global batch is split over the processes in the order DistributedSampler
gives, so N processes see the same batches as one. At the end rank 0 exports the bundle
`<out>/model.npz`. With `--progress-json` rank 0 also prints one JSON object per line
(`JsonProgress`: start, step, epoch, done, error, warning) for the Blender add-on, instead of the
progress bars.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DistributedSampler
from tqdm import tqdm

from addon.core.atomic import write_atomic
from addon.core.errors import CourtsideError

from .balance import balanced_sequences, kind_shares
from .config import TrainConfig
from .data import Dataset, load_dataset
from .export import export_bundle
from .model import (ControlAutoencoder, ControlDiscriminator, PhaseFeedback, SequenceUnroll, build_motion_model,
                    discriminator_loss, generator_loss)

CHECKPOINT = "checkpoint.pt"
CHECKPOINT_FORMAT = "courtside-checkpoint"
CHECKPOINT_VERSION = 1
BUNDLE = "model.npz"


# -- processes --------------------------------------------------------------------------------------

@dataclass
class Context:
    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1


def setup(config: TrainConfig) -> Context:
    """One process, or one of torchrun's (RANK / WORLD_SIZE / LOCAL_RANK in the environment)."""
    if config.threads:
        torch.set_num_threads(config.threads)
    if config.device == "cuda" and not torch.cuda.is_available():
        raise CourtsideError("--device cuda: no CUDA device is available to torch (train on cpu)")
    world, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    device = torch.device("cuda", local) if config.device == "cuda" else torch.device("cpu")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Context(rank, world, device)


def epoch_seed(seed: int, epoch: int, stream: int) -> int:
    return (seed * 1_000_003 + epoch * 7_919 + stream * 104_729) % (2 ** 62)


def _sum(ctx: Context, value: float) -> float:
    if not ctx.distributed:
        return value
    t = torch.tensor([value], dtype=torch.float64, device=ctx.device)
    dist.all_reduce(t)
    return float(t.item())


def _mean(ctx: Context, value: float) -> float:
    return _sum(ctx, value) / ctx.world


def _average_gradients(ctx: Context, module: torch.nn.Module) -> None:
    """Gradient averaging for the control GAN, whose alternating generator / discriminator steps do
    not fit DDP's one-forward-one-backward contract."""
    if ctx.distributed:
        for p in module.parameters():
            if p.grad is not None:
                dist.all_reduce(p.grad)
                p.grad /= ctx.world


# -- the learning-rate / weight-decay schedule (AdamWR) -----------------------------------------------

def restart_multiplier(step: int, steps_per_epoch: int, period: int, mult: int) -> float:
    """Cosine annealing with warm restarts, per step: 1 at each restart, -> 0 at the cycle's end."""
    t, length = step / max(steps_per_epoch, 1), float(period)
    while t >= length:
        t -= length
        length *= mult
    return 0.5 * (1.0 + math.cos(math.pi * t / length))


def make_motion_optimiser(config: TrainConfig, model, steps_per_epoch: int):
    """AdamW whose learning rate and decoupled weight decay both follow the restart schedule.

    The reference decays w -= eta_t * wd_norm * w with wd_norm = wd / sqrt(batches per epoch * Te);
    torch's AdamW decays w -= lr_t * weight_decay * w, so weight_decay = wd_norm / lr.
    """
    wd_norm = config.weight_decay / math.sqrt(max(steps_per_epoch, 1) * config.restart_period)
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=wd_norm / config.lr,
                                  fused=True)  # one kernel for all parameters: 4x faster steps on CPU
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimiser, lambda step: restart_multiplier(step, steps_per_epoch, config.restart_period, config.restart_mult))
    return optimiser, schedule


# -- the data on the device ----------------------------------------------------------------------------

class Tensors:
    """Normalised X, G, Y on the device, the training sequences and the control-model rows."""

    def __init__(self, data: Dataset, device: torch.device, balance_share: float = 0.0):
        def norm(a, mean, std):
            return torch.from_numpy((a - mean) / std).to(device=device, dtype=torch.float32)

        self.X = norm(data.X, data.x_mean, data.x_std)
        self.G = norm(data.G, data.g_mean, data.g_std)
        self.Y = norm(data.Y, data.y_mean, data.y_std)
        # unknown targets: weight 0 in the loss (and 0 in Y, so nothing can read their placeholder)
        self.Y_known = None if data.y_known is None else torch.from_numpy(data.y_known).to(device=device,
                                                                                          dtype=torch.float32)
        if self.Y_known is not None:
            self.Y *= self.Y_known
        sequences = balanced_sequences(data.X, data.training_sequences(), data.layout, balance_share)
        self.sequences = torch.from_numpy(sequences).to(device)
        self.validation = torch.from_numpy(data.validation_rows()).to(device)
        self.train_rows = torch.from_numpy(data.training_rows()).to(device)
        self.control = data.layout.input("control")


def _batches(ctx: Context, count: int, global_batch: int, seed: int, epoch: int) -> list[torch.Tensor]:
    """This process's share of each global batch of a shuffled epoch (DistributedSampler order)."""
    if global_batch % ctx.world:
        raise CourtsideError(f"the batch size {global_batch} does not split over {ctx.world} processes")
    sampler = DistributedSampler(range(count), num_replicas=ctx.world, rank=ctx.rank, shuffle=True, seed=seed,
                                 drop_last=True)
    sampler.set_epoch(epoch)
    order = torch.tensor(list(sampler), dtype=torch.int64)
    per = global_batch // ctx.world
    return [order[i * per:(i + 1) * per] for i in range(len(order) // per)]


def steps_per_epoch(count: int, global_batch: int) -> int:
    return count // global_batch


# -- checkpoints -------------------------------------------------------------------------------------------

def previous_checkpoint(path) -> Path:
    """The checkpoint before `path`'s newest, kept as a fallback: `checkpoint.previous.pt`."""
    path = Path(path)
    return path.with_name(f"{path.stem}.previous{path.suffix}")


@contextlib.contextmanager
def interrupts_deferred():
    """Ctrl-C (SIGINT, how the Blender panel cancels a run) held until the block is over, then
    raised: the checkpoint and its history.json are written as one, so the epoch the panel reports
    for a cancelled run is the epoch `--resume` continues from. Only in the main thread (where
    Python takes signals); elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def save_checkpoint(path, state: dict) -> None:
    """Atomic: a kill or a full disk at any moment leaves the previous checkpoint intact. The one
    being replaced is kept as `previous_checkpoint(path)`, the fallback when the newest is unreadable."""
    path = Path(path)
    try:
        if path.is_file():
            _keep_previous(path, previous_checkpoint(path))
        write_atomic(path, lambda f: torch.save(state, f))
    except CourtsideError as exc:
        cause = exc.__cause__
        reason = (cause.strerror or str(cause)) if isinstance(cause, OSError) else exc.problem
        raise CourtsideError(f"could not write the checkpoint ({reason}); the last good checkpoint is kept "
                             "and `--resume` continues from it", path) from exc


def _keep_previous(path: Path, previous: Path) -> None:
    """`previous` becomes the current `path` without copying: a hard link under a temporary name
    (its name is one `core.atomic` recognises, so a kill here leaves nothing it will not clean up),
    renamed over `previous`. Where the filesystem has no hard links, an atomic copy."""
    link = previous.with_name(f".{previous.name}.{os.getpid()}-prevlink.tmp")
    try:
        link.unlink(missing_ok=True)
        os.link(path, link)
        os.replace(link, previous)
        return
    except OSError:
        try:
            link.unlink(missing_ok=True)
        except OSError:
            pass
    with open(path, "rb") as source:
        write_atomic(previous, lambda f: shutil.copyfileobj(source, f, 1 << 20))


def load_checkpoint(path) -> dict:
    """The checkpoint at `path`; never runs pickled code (`weights_only`: tensors and plain data only)."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise CourtsideError(f"not a readable checkpoint ({type(exc).__name__}: {exc})", path) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CourtsideError("not a Courtside checkpoint", path)
    if state.get("version") != CHECKPOINT_VERSION:
        raise CourtsideError(f"checkpoint version {state.get('version')} is not supported", path)
    return state


def load_latest_checkpoint(path) -> tuple[dict, str | None]:
    """(state, note) from the newest readable checkpoint: `path`, or, when that one is missing or
    damaged, the previous one; `note` says which was used and why (None when the newest was fine).
    A damaged newest checkpoint is moved aside to `checkpoint.corrupt.pt` (kept for a look, and so
    the next save does not turn it into the fallback). Neither readable: the newest one's error."""
    path = Path(path)
    previous = previous_checkpoint(path)
    if not path.is_file() and previous.is_file():
        state = load_checkpoint(previous)
        return state, (f"{path} is missing; resuming from the previous checkpoint {previous} "
                       f"(after epoch {state.get('epoch')})")
    try:
        return load_checkpoint(path), None
    except CourtsideError as newest:
        if not previous.is_file():
            raise CourtsideError(f"{newest.problem}; there is no previous checkpoint to fall back to "
                                 "(start a new run in another --out)", path) from None
        try:
            state = load_checkpoint(previous)
        except CourtsideError as older:
            raise CourtsideError(f"{newest.problem}, and the previous checkpoint {previous} is not usable either "
                                 f"({older.problem})", path) from None
        corrupt = path.with_name(f"{path.stem}.corrupt{path.suffix}")
        try:
            os.replace(path, corrupt)
            moved = f"moved it to {corrupt.name} and "
        except OSError:
            moved = ""
        return state, (f"{path}: {newest.problem}; {moved}resuming from the previous checkpoint {previous} "
                       f"(after epoch {state.get('epoch')}), so that epoch is trained again")


# -- one epoch of each model -------------------------------------------------------------------------------

def motion_epoch(ctx, config, net, optimiser, schedule, data: Tensors, epoch: int, state: dict, bar,
                 report=None) -> float:
    batches = _batches(ctx, len(data.sequences), config.batch_size, config.seed, epoch)
    feedback_draws = torch.Generator().manual_seed(epoch_seed(config.seed, epoch, 1))
    length = data.sequences.shape[1]
    net.train()
    total = 0.0
    for batch in batches:
        # drawn for the whole global batch, so any number of processes takes the same draws
        draws = torch.rand(config.batch_size, length - 1, generator=feedback_draws) < config.teacher_forcing
        rows = data.sequences[batch.to(data.sequences.device)]
        y = net(data.X[rows], data.G[rows], draws[ctx.rank::ctx.world].to(ctx.device))
        loss = target_loss(y, data.Y[rows], None if data.Y_known is None else data.Y_known[rows])
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        schedule.step()
        value = _mean(ctx, loss.item())
        total += value
        state["step"] += 1
        state["losses"].append(value)
        _progress(ctx, config, bar, state, epoch, value, schedule.get_last_lr()[0], report=report)
    return total / max(len(batches), 1)


def control_epoch(ctx, config, autoencoder, discriminator, opt_g, opt_d, data: Tensors, epoch: int, state: dict,
                  bar, report=None) -> float:
    batches = _batches(ctx, len(data.train_rows), config.control_batch_size, config.seed, epoch)
    autoencoder.train()
    discriminator.train()
    total = 0.0
    for batch in batches:
        real = data.X[data.train_rows[batch.to(data.train_rows.device)], data.control]
        discriminator.requires_grad_(False)
        g_loss, reconstruction, fake = generator_loss(autoencoder, discriminator, real, config.control_adversarial)
        opt_g.zero_grad(set_to_none=True)
        g_loss.backward()
        _average_gradients(ctx, autoencoder)
        opt_g.step()
        discriminator.requires_grad_(True)
        d_loss = discriminator_loss(discriminator, real, fake)
        opt_d.zero_grad(set_to_none=True)
        d_loss.backward()
        _average_gradients(ctx, discriminator)
        opt_d.step()
        value = _mean(ctx, reconstruction.item())
        total += value
        state["control_step"] += 1
        state["control_losses"].append([value, _mean(ctx, d_loss.item())])
        _progress(ctx, config, bar, state, epoch, value, config.control_lr, prefix="control ", report=report)
    return total / max(len(batches), 1)


@torch.no_grad()
def validation_loss(model, data: Tensors, chunk: int = 4096) -> float | None:
    if len(data.validation) == 0:
        return None
    model.eval()
    total, count = 0.0, 0
    for start in range(0, len(data.validation), chunk):
        rows = data.validation[start:start + chunk]
        known = None if data.Y_known is None else data.Y_known[rows]
        total += target_loss(model(data.X[rows], data.G[rows]), data.Y[rows], known, reduction="sum").item()
        count += rows.numel() * data.Y.shape[1] if known is None else known.sum().item()
    return total / max(count, 1)


def target_loss(y: torch.Tensor, target: torch.Tensor, known: torch.Tensor | None, reduction: str = "mean"):
    """Squared error over the known targets (`known` 1 / 0, None: all): their mean, or their sum."""
    if known is None:
        return F.mse_loss(y, target, reduction=reduction)
    total = ((y - target) ** 2 * known).sum()
    return total if reduction == "sum" else total / known.sum().clamp(min=1.0)


def _progress(ctx, config, bar, state, epoch, loss, lr, prefix="", report=None):
    if report is not None:
        report.step(state, epoch, "control" if prefix else "motion", loss, lr)
    if bar is not None:
        bar.update(1)
        bar.set_postfix_str(f"loss {loss:.4f} lr {lr:.2e}", refresh=False)
    step = state["control_step" if prefix else "step"]
    if ctx.main and config.log_every and step % config.log_every == 0:
        print(f"{prefix}step {step} epoch {epoch + 1} loss {loss:.6f}", flush=True)


# -- machine-readable progress (--progress-json) ---------------------------------------------------------------

def _json_value(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None  # strict JSON has no NaN / inf
    return value


def emit_json(event: str, **fields) -> None:
    """One progress object as one line on stdout."""
    print(json.dumps({"event": event, **{k: _json_value(v) for k, v in fields.items()}}), flush=True)


class JsonProgress:
    """`--progress-json` (rank 0): one JSON object per line on stdout, for the Blender add-on.

    Events: "start", "step", "epoch", "done" and "error" (with "message"). Fields: `step` and
    `total_steps` (motion and control steps together), `epoch` (1-based: the one running or just
    finished) and `epochs` (motion + control), `model` ("motion" / "control"), `loss`, `val_loss`,
    `eta_s` (seconds left), `bundle` (done). A non-finite number is null. Step lines come at most
    every `interval` seconds; every epoch has its own line.
    """

    def __init__(self, config: TrainConfig, motion_steps: int, control_steps: int, state: dict,
                 interval: float = 0.05):
        self.steps = {"motion": motion_steps * config.epochs, "control": control_steps * config.control_epochs}
        self.total_steps = sum(self.steps.values())
        self.epochs = config.epochs + config.control_epochs
        self.interval = interval
        self.first = {"motion": state["step"], "control": state["control_step"]}
        self.done = dict(self.first)
        self.seconds = {"motion": 0.0, "control": 0.0}
        self.clock = time.perf_counter()
        self.last_line = -math.inf

    def eta(self) -> float | None:
        """Seconds left, from this process's time per step of each model (the other's when unmeasured)."""
        rate = {m: self.seconds[m] / (self.done[m] - self.first[m]) for m in self.steps
                if self.done[m] > self.first[m]}
        if not rate:
            return None
        fallback = next(iter(rate.values()))
        return sum(max(self.steps[m] - self.done[m], 0) * rate.get(m, fallback) for m in self.steps)

    def start(self, state: dict, resumed: bool) -> None:
        self.clock = time.perf_counter()
        emit_json("start", step=sum(self.done.values()), total_steps=self.total_steps, epoch=state["epoch"],
                  epochs=self.epochs, resumed=resumed)

    def step(self, state: dict, epoch: int, model: str, loss: float, lr: float) -> None:
        now = time.perf_counter()
        self.seconds[model] += now - self.clock
        self.clock = now
        self.done = {"motion": state["step"], "control": state["control_step"]}
        if now - self.last_line < self.interval:
            return
        self.last_line = now
        emit_json("step", step=state["step"] + state["control_step"], total_steps=self.total_steps,
                  epoch=epoch + 1, epochs=self.epochs, model=model, loss=loss, lr=lr, eta_s=self.eta())

    def epoch(self, row: dict, state: dict, checkpoint: Path) -> None:
        self.clock = time.perf_counter()  # validation and checkpoint time is not step time
        emit_json("epoch", step=state["step"] + state["control_step"], total_steps=self.total_steps,
                  epoch=row["epoch"], epochs=self.epochs, model=row["model"], loss=row["train"],
                  val_loss=row["validation"], lr=row["lr"], seconds=row["seconds"], eta_s=self.eta(),
                  checkpoint=str(checkpoint))

    def finish(self, state: dict, bundle: Path, size: int) -> None:
        emit_json("done", step=state["step"] + state["control_step"], total_steps=self.total_steps,
                  epoch=state["epoch"], epochs=self.epochs, bundle=str(bundle), size_bytes=size, eta_s=0.0)


# -- the run -------------------------------------------------------------------------------------------------

def train(config: TrainConfig, resume: bool = False) -> dict:
    """Train the run in `config.out` (`resume`: from its checkpoint); returns the final state and paths."""
    try:
        return _train(config, resume)
    except CourtsideError as exc:
        if config.progress_json and int(os.environ.get("RANK", "0")) == 0:
            emit_json("error", message=str(exc))
        raise


def _train(config: TrainConfig, resume: bool) -> dict:
    problems = config.problems()
    if problems:
        raise CourtsideError("bad training configuration: " + "; ".join(problems))
    ctx = setup(config)
    out = Path(config.out)
    checkpoint_path = out / CHECKPOINT
    data = load_dataset(config.dataset)
    if ctx.main:
        out.mkdir(parents=True, exist_ok=True)
        for stale in out.glob(".*.tmp"):  # left by a process killed while writing
            stale.unlink(missing_ok=True)
        print(f"courtside training: {ctx.world} process(es) on {ctx.device}\n{config.describe()}\n"
              f"dataset {config.dataset}: {data.rows} frames, {len(data.training_sequences())} training sequences "
              f"of {data.sequence_length}, {len(data.validation_rows())} validation frames, hash {data.hash[:12]}\n"
              f"{data.layout.describe().splitlines()[0]}", flush=True)
        if config.epochs and config.epochs not in config.restart_ends():
            print(f"note: {config.epochs} epochs stops inside a cosine cycle (cycles end at "
                  f"{', '.join(map(str, config.restart_ends()))})", flush=True)
    resume_state = _resume_state(ctx, config, checkpoint_path, data, resume)

    torch.manual_seed(config.seed)
    tensors = Tensors(data, ctx.device, config.balance_share)
    if ctx.main and config.balance_share > 0:
        before = kind_shares(data.X, data.training_sequences(), data.layout)
        after = kind_shares(data.X, tensors.sequences.cpu().numpy(), data.layout)
        print(f"balanced to {config.balance_share:g}: {len(tensors.sequences)} sequences drawn an epoch; share "
              + ", ".join(f"{k} {100 * before[k]:.1f} -> {100 * after[k]:.1f} %" for k in before), flush=True)
    model = build_motion_model(config, data.layout, data.g_mean, data.g_std).to(ctx.device)
    feedback = PhaseFeedback(data.layout, data.g_mean, data.g_std, data.y_mean, data.y_std).to(ctx.device)
    net = SequenceUnroll(model, feedback)
    if ctx.distributed:
        net = DistributedDataParallel(net, device_ids=[ctx.device.index] if ctx.device.type == "cuda" else None)
    motion_steps = steps_per_epoch(len(tensors.sequences), config.batch_size)
    if config.epochs and motion_steps == 0:
        raise CourtsideError(f"{len(tensors.sequences)} training sequences make no batch of {config.batch_size}",
                             config.dataset)
    optimiser, schedule = make_motion_optimiser(config, model, motion_steps)
    autoencoder = ControlAutoencoder.from_config(config, data.layout).to(ctx.device)
    discriminator = ControlDiscriminator(autoencoder.encoder[0].in_features, config.control_disc_hidden).to(ctx.device)
    opt_g = torch.optim.Adam(autoencoder.parameters(), lr=config.control_lr, weight_decay=config.control_weight_decay)
    opt_d = torch.optim.Adam(discriminator.parameters(), lr=config.control_lr,
                             weight_decay=config.control_weight_decay)
    modules = {"model": model, "optimiser": optimiser, "schedule": schedule, "autoencoder": autoencoder,
               "discriminator": discriminator, "opt_g": opt_g, "opt_d": opt_d}

    state = {"epoch": 0, "step": 0, "control_step": 0, "losses": [], "control_losses": [], "history": []}
    if resume_state is not None:
        for name, module in modules.items():
            module.load_state_dict(resume_state[name])
        state = {k: resume_state[k] for k in state}
        _restore_rng(resume_state["rng"])
        if ctx.main:
            print(f"resuming after epoch {state['epoch']} (step {state['step']})", flush=True)
    elif ctx.main:
        write_atomic(out / "config.json", lambda f: f.write(json.dumps(config.to_json(), indent=1).encode()))

    total_epochs = config.epochs + config.control_epochs
    control_steps = steps_per_epoch(len(tensors.train_rows), config.control_batch_size)
    report = JsonProgress(config, motion_steps, control_steps, state) if ctx.main and config.progress_json else None
    if report is not None:
        report.start(state, resume_state is not None)
    started, first_epoch = time.perf_counter(), state["epoch"]
    for epoch in range(state["epoch"], total_epochs):
        torch.manual_seed(epoch_seed(config.seed, epoch, 2 + ctx.rank))  # dropout of this epoch, this process
        motion = epoch < config.epochs
        steps = motion_steps if motion else control_steps
        bar = tqdm(total=steps, desc=f"epoch {epoch + 1}/{total_epochs}" + ("" if motion else " control"),
                   leave=False, dynamic_ncols=True, file=sys.stderr) \
            if ctx.main and config.progress and not config.progress_json else None
        t0 = time.perf_counter()
        if motion:
            loss = motion_epoch(ctx, config, net, optimiser, schedule, tensors, epoch, state, bar, report)
            val = validation_loss(model, tensors) if ctx.main else None
            row = {"epoch": epoch + 1, "model": "motion", "train": loss, "validation": val,
                   "lr": schedule.get_last_lr()[0], "step": state["step"]}
        else:
            loss = control_epoch(ctx, config, autoencoder, discriminator, opt_g, opt_d, tensors, epoch, state, bar,
                                 report)
            row = {"epoch": epoch + 1, "model": "control", "train": loss, "validation": None,
                   "lr": config.control_lr, "step": state["control_step"]}
        if bar is not None:
            bar.close()
        row["seconds"] = time.perf_counter() - t0
        state["history"].append(row)
        state["epoch"] = epoch + 1
        _checkpoint(ctx, config, checkpoint_path, modules, state, data)
        if report is not None:
            report.epoch(row, state, checkpoint_path)
        if ctx.main:
            done = epoch + 1 - first_epoch
            eta = (time.perf_counter() - started) / done * (total_epochs - epoch - 1)
            val_text = f" val {row['validation']:.4f}" if row["validation"] is not None else ""
            print(f"epoch {epoch + 1}/{total_epochs} {row['model']} train {loss:.4f}{val_text} "
                  f"lr {row['lr']:.2e} {row['seconds']:.1f}s, eta {_duration(eta)}; checkpoint {checkpoint_path}",
                  flush=True)

    result = dict(state, checkpoint=str(checkpoint_path), bundle=None)
    if ctx.main:
        bundle = out / BUNDLE
        size = export_bundle(bundle, model, data, config, autoencoder if config.control_epochs else None,
                             training=_training_summary(state), float16=config.float16)
        print(f"bundle {bundle}: {size / 2 ** 20:.2f} MiB ({'float16' if config.float16 else 'float32'})", flush=True)
        result["bundle"] = str(bundle)
        if report is not None:
            report.finish(state, bundle, size)
    if ctx.distributed:
        dist.barrier()
        dist.destroy_process_group()
    return result


def _resume_state(ctx, config, checkpoint_path: Path, data: Dataset, resume: bool) -> dict | None:
    exists = checkpoint_path.is_file() or previous_checkpoint(checkpoint_path).is_file()
    if exists and not resume:
        raise CourtsideError("the run folder already holds a checkpoint: resume it (--resume) or choose another "
                             "--out", checkpoint_path)
    if not exists:
        if resume and ctx.main:
            print(f"no checkpoint in {checkpoint_path.parent}: starting a new run", flush=True)
        return None
    if ctx.distributed:  # rank 0 alone decides (and may move a damaged file); the others read what it chose
        note = None
        if ctx.main:
            _, note = load_latest_checkpoint(checkpoint_path)
        dist.barrier()
        state, _ = load_latest_checkpoint(checkpoint_path)
    else:
        state, note = load_latest_checkpoint(checkpoint_path)
    if note and ctx.main:
        print(f"warning: {note}", file=sys.stderr, flush=True)
        if config.progress_json:
            emit_json("warning", message=note)
        else:
            print(f"warning: {note}", flush=True)
    saved = TrainConfig.from_json(state["config"])
    if saved.checkpoint_settings() != config.checkpoint_settings():
        diff = {k: (v, config.checkpoint_settings()[k]) for k, v in saved.checkpoint_settings().items()
                if config.checkpoint_settings()[k] != v}
        raise CourtsideError(f"the checkpoint was made with other settings {diff} (saved, now); "
                             "use a new --out for a new run", checkpoint_path)
    if state["dataset_hash"] != data.hash:
        raise CourtsideError(f"the checkpoint was trained on another dataset (hash {state['dataset_hash'][:12]}, "
                             f"now {data.hash[:12]})", checkpoint_path)
    return state


def _checkpoint(ctx, config, path: Path, modules: dict, state: dict, data: Dataset) -> None:
    error = None
    if ctx.main:
        payload = {name: module.state_dict() for name, module in modules.items()}
        payload.update(state, format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION, config=config.to_json(),
                       dataset_hash=data.hash, rng=_rng_state(), world=ctx.world)
        try:
            with interrupts_deferred():  # (a cancel between the two left history.json an epoch behind)
                save_checkpoint(path, payload)
                write_atomic(path.parent / "history.json",
                             lambda f: f.write(json.dumps(state["history"], indent=1).encode()))
        except CourtsideError as exc:
            error = exc
    if ctx.distributed:  # every process stops when rank 0 could not save
        flag = torch.tensor([0 if error is None else 1], device=ctx.device)
        dist.broadcast(flag, 0)
        if flag.item() and error is None:
            raise CourtsideError("rank 0 could not write the checkpoint; stopping", path)
    if error is not None:
        raise error


def _rng_state() -> dict:
    rng = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        rng["cuda"] = torch.cuda.get_rng_state_all()
    return rng


def _restore_rng(rng: dict) -> None:
    torch.set_rng_state(rng["torch"])
    if "cuda" in rng and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(rng["cuda"])


def _training_summary(state: dict) -> dict:
    motion = [r for r in state["history"] if r["model"] == "motion"]
    return {"epochs": len(motion), "steps": state["step"], "control_steps": state["control_step"],
            "final_train_loss": motion[-1]["train"] if motion else None,
            "final_validation_loss": motion[-1]["validation"] if motion else None}


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}h{seconds // 60 % 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"
