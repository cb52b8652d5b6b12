"""Training: SGD with warm-up and linear decay, EMA of the weights, a checkpoint after
every epoch, and resumption that reaches the same weights as a run never stopped.

The recipe is Ultralytics' for YOLOv8 (three parameter groups: conv/linear weights with
weight decay, norm weights and biases without; linear warm-up of the learning rate and
momentum over ``warmup_epochs``, the biases' rate falling from ``warmup_bias_lr``; EMA
decay ramped as ``d · (1 − exp(−u/τ))``), with two differences stated: the warm-up lasts
exactly ``warmup_epochs`` (no 100-step floor, which would outlast a short CPU run) and
the loss is not scaled by a nominal batch of 64 (no gradient accumulation).

Determinism: the batch order of epoch ``e`` is a permutation drawn from a generator
seeded with ``(seed, e)``, and image ``i``'s augmentation in it from ``(seed, e, i)``
(:class:`~damwatch.detect.augment.Augmenter`), so neither depends on where a run was
resumed; everything else is the saved state (model, EMA, momentum buffers, the Wise-IoU running mean, the
update count, and on a GPU the AMP gradient scaler's). On CPU the same thread count then
gives the same bits.
"""

from __future__ import annotations

import copy
import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from damwatch.detect.augment import Augmenter
from damwatch.detect.loss import DetectionLoss
from damwatch.detect.model import DetectionModel
from damwatch.detect.weights import read_sidecar, read_tensors, state_tensors, write_tensors
from damwatch.errors import ConfigError
from damwatch.params import DetectParams

__all__ = ["EMA", "Sample", "TrainResult", "batch_order", "lr_factor", "train"]

Sample = tuple[Tensor, Tensor]
"""One training image: ``(3, imgsz, imgsz)`` float 0–1, and ``(n, 5)`` boxes ``class, x0, y0,
x1, y1`` in its pixels."""

CHECKPOINT = "last.safetensors"
WEIGHTS = "best.safetensors"
METRICS = "metrics.csv"


class EMA:
    """Exponential moving average of a model's floating-point state (weights and BN statistics).

    Parameters
    ----------
    model
        Copied (deeply) as the average's start.
    decay, tau
        The average keeps ``d = decay · (1 − exp(−updates / tau))`` of itself per update.
    """

    def __init__(self, model: nn.Module, decay: float = 0.9999, tau: float = 2000.0) -> None:
        self.module = copy.deepcopy(model).eval().requires_grad_(False)
        self.decay, self.tau = decay, tau
        self.updates = 0

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """Fold in the model's current state."""
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.tau))
        current = model.state_dict()
        for k, v in self.module.state_dict().items():
            if v.dtype.is_floating_point:
                v.mul_(d).add_(current[k].detach(), alpha=1 - d)
            else:
                v.copy_(current[k])


def lr_factor(epoch: int, epochs: int, lrf: float) -> float:
    """Linear decay of the learning rate: 1 at epoch 0, ``lrf`` after the last."""
    return (1 - epoch / epochs) * (1.0 - lrf) + lrf


def batch_order(n: int, seed: int, epoch: int) -> Tensor:
    """The sample order ``(n,)`` of one epoch, from ``(seed, epoch)`` alone."""
    gen = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))
    return torch.randperm(n, generator=gen)


def _param_groups(model: nn.Module) -> list[list[nn.Parameter]]:
    """Conv/linear weights (decayed), norm weights, biases."""
    decayed: list[nn.Parameter] = []
    norms: list[nn.Parameter] = []
    biases: list[nn.Parameter] = []
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            if not p.requires_grad:
                continue
            if name == "bias":
                biases.append(p)
            elif (
                isinstance(module, nn.BatchNorm2d | nn.LayerNorm) or p.ndim <= 1 or name in ("gamma", "beta")
            ):
                norms.append(p)
            else:
                decayed.append(p)
    return [decayed, norms, biases]


def _interp(x: float, x1: float, y0: float, y1: float) -> float:
    return y0 + (y1 - y0) * min(max(x / x1, 0.0), 1.0) if x1 > 0 else y1


@dataclass(frozen=True)
class TrainResult:
    """Attributes
    ----------
    history
        One row per epoch: ``epoch``, ``box``, ``cls``, ``dfl``, ``loss`` (epoch means of the
        ``λ·L`` terms and their sum), ``lr``.
    weights
        The EMA weights written after the last epoch (``best.safetensors``).
    checkpoint
        The last checkpoint (``last.safetensors``).
    """

    history: list[dict[str, float]]
    weights: Path
    checkpoint: Path


def _collate(samples: list[Sample]) -> tuple[Tensor, Tensor]:
    images = torch.stack([s[0] for s in samples])
    rows = [
        torch.cat((torch.full((len(t), 1), float(i)), t.to(images.dtype)), 1)
        for i, (_, t) in enumerate(samples)
    ]
    return images, torch.cat(rows) if rows else torch.zeros(0, 6)


def train(
    model: DetectionModel,
    data: Sequence[Sample],
    params: DetectParams,
    out_dir: str | Path,
    *,
    resume: bool = False,
    stop_after_epochs: int | None = None,
    sidecar_extra: dict[str, Any] | None = None,
    on_epoch: Callable[[dict[str, float]], None] | None = None,
    device: str | None = None,
    validate: Callable[[nn.Module], dict[str, float]] | None = None,
) -> TrainResult:
    """Train ``model`` in place on ``data`` for ``params.epochs`` epochs.

    Parameters
    ----------
    out_dir
        Receives ``last.safetensors`` (+ ``.json``) after every epoch, ``metrics.csv`` and,
        at the end, ``best.safetensors`` (+ ``.json``, the EMA weights).
    resume
        Continue from ``out_dir/last.safetensors``, which must be of the same variant,
        scale, classes and imgsz.
    stop_after_epochs
        Return after this many epochs in all (a planned interruption; the checkpoint is
        what a killed run would leave).
    sidecar_extra
        Merged into every sidecar (e.g. data and params hashes).
    on_epoch
        Called with each epoch's history row.
    validate
        Scores the EMA weights after every epoch (e.g. mAP50 on held-out images); its
        values join that epoch's row of the history and ``metrics.csv``. It chooses
        nothing: the weights kept are the last epoch's.
    device
        ``cpu``, ``cuda`` …; ``None``: the first GPU when there is one, else the CPU. On
        a GPU the forward pass and loss run in float16 autocast with a gradient scaler
        (AMP); on the CPU in float32, bit for bit as without this option. Checkpoints and
        weights are saved from the CPU either way.

    Raises
    ------
    ConfigError
        ``data`` is empty, an image is not ``imgsz`` square, or the checkpoint to resume
        is of another model.
    """
    out = Path(out_dir)
    if not data:
        raise ConfigError("detect training: no training images")
    size = params.imgsz
    if tuple(data[0][0].shape) != (3, size, size):
        raise ConfigError(
            f"detect training: images must be (3, {size}, {size}), not {tuple(data[0][0].shape)}"
        )
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    amp = dev.type == "cuda"
    model.to(dev).train()
    nb = math.ceil(len(data) / params.batch)
    wiou_momentum = params.wiou_momentum or 1 - 0.05 ** (1 / (params.epochs * nb))
    crit = DetectionLoss(
        model.nc,
        model.stride,
        model.head.reg_max,
        box_loss=params.box_loss,
        box=params.box_gain,
        cls=params.cls_gain,
        dfl=params.dfl_gain,
        wiou_momentum=wiou_momentum,
    ).to(dev)
    scaler = torch.amp.GradScaler(dev.type, enabled=amp)
    decayed, norms, biases = _param_groups(model)
    opt = torch.optim.SGD(
        [
            {"params": decayed, "weight_decay": params.weight_decay},
            {"params": norms, "weight_decay": 0.0},
            {"params": biases, "weight_decay": 0.0},
        ],
        lr=params.lr0,
        momentum=params.momentum,
        nesterov=True,
    )
    ema = EMA(model, params.ema_decay, params.ema_tau)
    ident: dict[str, Any] = {
        "variant": model.variant,
        "scale": model.scale,
        "nc": model.nc,
        "imgsz": size,
        "box_loss": params.box_loss,
    }
    history: list[dict[str, float]] = []
    start = 0
    ckpt = out / CHECKPOINT
    if resume:
        start, history = _restore(ckpt, ident, model, ema, opt, crit)
        scaled = read_sidecar(ckpt).get("grad_scaler")
        if amp and scaled:
            scaler.load_state_dict(scaled)
    augment = (
        Augmenter(
            size,
            mosaic=params.mosaic,
            fliplr=params.fliplr,
            scale=params.aug_scale,
            translate=params.aug_translate,
            hsv_h=params.hsv_h,
            hsv_s=params.hsv_s,
            hsv_v=params.hsv_v,
            seed=params.seed,
        )
        if params.augment
        else None
    )
    n_warm = round(params.warmup_epochs * nb)
    last = params.epochs if stop_after_epochs is None else min(params.epochs, stop_after_epochs)
    for epoch in range(start, last):
        order = batch_order(len(data), params.seed, epoch).tolist()
        sums = torch.zeros(3)
        lf = lr_factor(epoch, params.epochs, params.lrf)
        for i in range(nb):
            ni = i + nb * epoch
            for j, group in enumerate(opt.param_groups):
                start_lr = params.warmup_bias_lr if j == 2 else 0.0
                group["lr"] = _interp(ni, n_warm, start_lr, params.lr0 * lf)
                group["momentum"] = _interp(ni, n_warm, params.warmup_momentum, params.momentum)
            chosen = order[i * params.batch : (i + 1) * params.batch]
            images, targets = _collate([augment(data, epoch, k) if augment else data[k] for k in chosen])
            images, targets = images.to(dev, non_blocking=True), targets.to(dev, non_blocking=True)
            with torch.autocast(dev.type, dtype=torch.float16, enabled=amp):
                loss, parts = crit(model(images), targets)
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.unscale_(opt)
            nn.utils.clip_grad_norm_(model.parameters(), max_norm=10.0)
            scaler.step(opt)
            scaler.update()
            ema.update(model)
            sums += parts.detach().float().cpu()
        mean = (sums / nb).tolist()
        row = {"epoch": float(epoch + 1), "box": mean[0], "cls": mean[1], "dfl": mean[2], "loss": sum(mean)}
        row["lr"] = float(opt.param_groups[0]["lr"])
        if validate is not None:
            row |= validate(ema.module)
        history.append(row)
        scaled = {"grad_scaler": scaler.state_dict()} if amp else {}
        _save(ckpt, ident | (sidecar_extra or {}) | scaled, epoch + 1, history, model, ema, opt, crit)
        _write_csv(out / METRICS, history)
        if on_epoch is not None:
            on_epoch(row)
    weights = out / WEIGHTS
    if len(history) == params.epochs:
        side = ident | (sidecar_extra or {}) | {"epochs": params.epochs, "history": history}
        write_tensors(weights, state_tensors(ema.module, "model."), side)
    return TrainResult(history, weights, ckpt)


def _save(
    path: Path,
    ident: dict[str, Any],
    epochs_done: int,
    history: list[dict[str, float]],
    model: nn.Module,
    ema: EMA,
    opt: torch.optim.Optimizer,
    crit: nn.Module,
) -> None:
    tensors = (
        state_tensors(ema.module, "model.")
        | state_tensors(model, "train_model.")
        | state_tensors(crit, "loss.")
    )
    state = opt.state_dict()
    for idx, st in state["state"].items():
        for key, value in st.items():
            if isinstance(value, Tensor):
                tensors[f"optim.{idx}.{key}"] = value
    side = ident | {"epochs_done": epochs_done, "ema_updates": ema.updates, "history": history}
    write_tensors(path, tensors, side)


def _restore(
    path: Path,
    ident: dict[str, Any],
    model: nn.Module,
    ema: EMA,
    opt: torch.optim.Optimizer,
    crit: nn.Module,
) -> tuple[int, list[dict[str, float]]]:
    side = read_sidecar(path)
    for key, want in ident.items():
        if side.get(key) != want:
            raise ConfigError(
                f"{path}: cannot resume: the checkpoint's {key} is {side.get(key)!r}, this run's {want!r}"
            )
    tensors = read_tensors(path)

    def part(prefix: str) -> dict[str, Tensor]:
        return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}

    model.load_state_dict(part("train_model."), strict=True)
    ema.module.load_state_dict(part("model."), strict=True)
    crit.load_state_dict(part("loss."), strict=True)
    ema.updates = int(side["ema_updates"])
    state = opt.state_dict()
    optim: dict[int, dict[str, Tensor]] = {}
    for key, value in part("optim.").items():
        idx, name = key.split(".", 1)
        optim.setdefault(int(idx), {})[name] = value
    state["state"] = optim
    opt.load_state_dict(state)
    return int(side["epochs_done"]), list(side["history"])


def _write_csv(path: Path, history: list[dict[str, float]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)
    tmp.replace(path)
