"""Weights and checkpoints on disk: safetensors for tensors, a JSON sidecar for the rest.

``NAME.safetensors`` holds only tensors (no pickle: loading cannot run code), keyed
``model.…`` (the weights to use: the EMA in a trained model) and, in a training
checkpoint, also ``train_model.…``, ``optim.<i>.momentum_buffer`` and ``loss.…``.
``NAME.json`` says what they are: ``format``, ``variant``, ``scale``, ``nc``, ``imgsz``,
``box_loss``, the per-epoch history and, for a checkpoint, the epoch reached and the EMA's
update count; a caller adds what it knows (class names, data and params hashes) through
:func:`damwatch.detect.train.train`'s ``sidecar_extra``. A model is
rebuilt from the sidecar and the tensors loaded strictly into it, so weights of another
variant, scale or class count are refused with a message, never half-loaded.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load, save
from torch import Tensor

from damwatch.atomic import atomic_file, write_json_atomic
from damwatch.detect.model import VARIANTS, DetectionModel, build_model
from damwatch.errors import ConfigError, InputFileError

__all__ = [
    "FORMAT",
    "load_model",
    "model_hash",
    "read_json_sidecar",
    "read_sidecar",
    "read_tensors",
    "resolve_weights",
    "sidecar_path",
    "state_tensors",
    "write_tensors",
]

FORMAT = "damwatch-detector-1"
"""The sidecar's ``format`` value."""


def sidecar_path(path: str | Path) -> Path:
    """``NAME.json`` beside ``NAME.safetensors``."""
    return Path(path).with_suffix(".json")


def write_tensors(path: str | Path, tensors: dict[str, Tensor], sidecar: dict[str, Any]) -> None:
    """Write ``tensors`` (contiguous copies) and the sidecar (``format`` added), each atomically."""
    blob = save({k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()})
    with atomic_file(path) as fh:
        fh.write(blob)
    write_json_atomic({"format": FORMAT, **sidecar}, sidecar_path(path))


def read_sidecar(path: str | Path) -> dict[str, Any]:
    """The sidecar of ``path`` (``.safetensors`` or ``.json``), checked for its format.

    Raises
    ------
    InputFileError
        It is missing, not JSON or not a damwatch detector's.
    """
    return read_json_sidecar(sidecar_path(path), FORMAT, "the weights", "NAME.json next to NAME.safetensors")


def read_json_sidecar(side: Path, fmt: str, what: str, layout: str) -> dict[str, Any]:
    """A JSON sidecar whose ``format`` must be ``fmt`` (the weights' or an export's).

    Parameters
    ----------
    side
        The sidecar file.
    fmt
        Its expected ``format`` value.
    what, layout
        For the messages: whose sidecar it is (``"the weights"``) and where it belongs
        (``"NAME.json next to NAME.safetensors"``).

    Raises
    ------
    InputFileError
        It is missing, not JSON or of another format.
    """
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputFileError(side, f"no sidecar beside {what} ({layout})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputFileError(side, f"cannot read the sidecar of {what}: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise InputFileError(side, f"not the sidecar of {what} (expected format {fmt!r})")
    return doc


def read_tensors(path: str | Path) -> dict[str, Tensor]:
    """All tensors of a ``.safetensors`` file.

    Raises
    ------
    InputFileError
        It is missing or not a safetensors file.
    """
    src = Path(path)
    try:
        return load(src.read_bytes())
    except FileNotFoundError:
        raise InputFileError(src, "no such weights file") from None
    except (OSError, SafetensorError) as exc:
        raise InputFileError(src, f"not a readable safetensors file: {exc}") from None


def _prefixed(tensors: dict[str, Tensor], prefix: str) -> dict[str, Tensor]:
    return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}


def load_model(path: str | Path, *, variant: str | None = None, imgsz: int | None = None) -> DetectionModel:
    """Build the model a weights file describes and load its ``model.…`` tensors.

    Parameters
    ----------
    variant, imgsz
        What the caller expects; weights of another variant or input size are refused.

    Raises
    ------
    ConfigError
        The weights are of another variant or input size than asked, or do not fit the
        model their sidecar names.
    InputFileError
        The file or its sidecar cannot be read.
    """
    side = read_sidecar(path)
    got_variant, got_imgsz = side.get("variant"), side.get("imgsz")
    if variant is not None and got_variant != variant:
        raise ConfigError(
            f"{path}: weights of variant {got_variant!r}, not {variant!r}; "
            f"train {variant} or set detect.variant"
        )
    if imgsz is not None and got_imgsz != imgsz:
        raise ConfigError(
            f"{path}: weights trained at imgsz {got_imgsz}, not {imgsz}; use detect.imgsz = {got_imgsz}"
        )
    if got_variant not in VARIANTS:
        raise ConfigError(f"{sidecar_path(path)}: unknown variant {got_variant!r}")
    model = build_model(str(got_variant), str(side.get("scale")), int(side.get("nc", 1)))
    state = _prefixed(read_tensors(path), "model.")
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise ConfigError(
            f"{path}: the tensors do not fit {got_variant}-{side.get('scale')}: {first}"
        ) from None
    return model.eval()


def state_tensors(module: torch.nn.Module, prefix: str) -> dict[str, Tensor]:
    """A module's state dict with every key prefixed (for :func:`write_tensors`)."""
    return {f"{prefix}{k}": v for k, v in module.state_dict().items()}


_HOME = Path(__file__).resolve().parents[2]
"""damwatch's own folder (the repository, in an editable install): where the shipped
``data/models/detector.safetensors`` lies."""


def resolve_weights(spec: str | Path) -> Path:
    """The weights file ``spec`` names: as given when absolute or found from the working
    folder, else under damwatch's own folder (the shipped model).

    Raises
    ------
    InputFileError
        Found in neither place; the message says how to get a model.
    """
    path = Path(spec)
    if path.is_absolute() or path.is_file():
        if not path.is_file():
            raise InputFileError(path, "no such weights file (train one: damwatch detect train)")
        return path
    shipped = _HOME / path
    if shipped.is_file():
        return shipped
    raise InputFileError(
        path,
        f"no such weights file here or in {_HOME}; train one (damwatch detect train, or dvc repro) "
        "or point detect.predict.weights / --weights at yours",
    )


def model_hash(path: str | Path) -> str:
    """The first 16 hex digits of the weights file's SHA-256: which model made a detection."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
