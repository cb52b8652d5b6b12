"""ONNX export of a detector and an ONNX Runtime :data:`~damwatch.detect.sliced.Predictor`.

:func:`export_onnx` writes the model's decoded predictions before NMS — what
:meth:`~damwatch.detect.model.DetectionModel.predict` returns, ``(B, 4 + nc, A)``: per
anchor an ``x, y, w, h`` box in input pixels, then the ``nc`` class scores after the
sigmoid — as one ONNX graph with the input ``images (B, 3, S, S)`` (float32 RGB, 0–1)
and the output ``pred``. ``S`` is fixed (the weights' ``imgsz`` unless another is asked
for); ``B`` is free unless ``dynamic_batch=False``. NMS is not in the graph:
:class:`OnnxPredictor` runs damwatch's own (:func:`~damwatch.detect.nms.non_max_suppression`)
on the output, so that ONNX and torch detections differ only by the graph's arithmetic.

The graph comes from torch's ``torch.export``-based exporter (the default of torch 2.13;
``onnxscript`` translates the ops). Two parts of the model are traced in an equivalent,
export-friendly form, numerically the same up to float rounding: ODConv runs its batch as
one convolution with ``B · groups`` groups, and an ONNX ``Conv``'s group count is a
constant, so the exported ODConv applies each sample's kernel as a batched matrix
product over the ``k × k`` shifted views of its input instead; and the anchor points and
strides, fixed by ``S``, are constants of the graph instead of being built at run time
(``make_anchors`` reads each stride as a Python number, which ``torch.export`` cannot
trace from a buffer).
The export is checked with ``onnx.checker`` and run in ONNX Runtime against torch on a
seeded random batch before anything is written.

Beside ``NAME.onnx`` goes ``NAME.onnx.json`` (``NAME.json`` may be the weights' own
sidecar): ``format``, ``variant``, ``scale``, ``nc``, ``imgsz`` (the export's) and
``train_imgsz`` (the weights'), ``names`` (when the weights' sidecar has them),
``strides``, ``input`` and ``output`` (name, shape with ``"batch"`` for a free batch,
dtype, meaning), ``weights`` (file name and SHA-256), ``opset``, ``torch``, ``onnx`` and
``onnxruntime`` versions, and ``check`` (the batch and the differences measured).
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from damwatch.atomic import atomic_file, write_json_atomic
from damwatch.detect.boxes import dist2bbox, xyxy2xywh
from damwatch.detect.layers.head import make_anchors
from damwatch.detect.layers.odconv import ODConv2d
from damwatch.detect.model import DetectionModel
from damwatch.detect.nms import non_max_suppression
from damwatch.detect.weights import load_model, read_json_sidecar, read_sidecar
from damwatch.errors import ConfigError, DamwatchError, InputFileError

__all__ = [
    "BOX_RTOL",
    "DEFAULT_OPSET",
    "INPUT_NAME",
    "ONNX_FORMAT",
    "OUTPUT_NAME",
    "SCORE_TOL",
    "ExportCheckError",
    "ExportResult",
    "OnnxPredictor",
    "export_onnx",
    "onnx_sidecar_path",
    "read_onnx_sidecar",
]

ONNX_FORMAT = "damwatch-detector-onnx-1"
"""The ONNX sidecar's ``format`` value."""

INPUT_NAME = "images"
"""The graph's input: ``(B, 3, S, S)`` float32 RGB in 0–1."""

OUTPUT_NAME = "pred"
"""The graph's output: ``(B, 4 + nc, A)`` xywh pixels, then class scores."""

DEFAULT_OPSET = 18
"""The ONNX opset torch 2.13's exporter translates to (another is reached by onnx's
version converter)."""

SCORE_TOL = 1e-4
"""Largest ``|onnxruntime − torch|`` of a class score (0–1) that :func:`export_onnx` accepts."""

BOX_RTOL = 1e-5
"""Largest ``|onnxruntime − torch|`` of a box coordinate that :func:`export_onnx` accepts,
as a share of the largest coordinate (or of the input size, if larger): boxes reach
``reg_max`` cells of the coarsest stride beyond their anchor, some 500 px whatever the
input size, where float32 rounds at 3e-5 px; 1e-5 of 960 px is 0.01 px."""


class ExportCheckError(DamwatchError):
    """The exported graph's output disagrees with torch's beyond the tolerances."""


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_onnx` wrote and measured.

    Attributes
    ----------
    onnx, sidecar
        The ``.onnx`` file and its ``.onnx.json`` sidecar.
    imgsz
        Input side ``S``, pixels.
    input_shape, output_shape
        ``("batch" or B, 3, S, S)`` and ``("batch" or B, 4 + nc, A)``.
    check_batch
        Images in the seeded random batch the graph was checked on.
    max_abs_diff
        ``max |onnxruntime − torch|`` over the whole output.
    max_abs_diff_boxes
        The same over the box coordinates, pixels.
    max_abs_diff_scores
        The same over the class scores.
    """

    onnx: Path
    sidecar: Path
    imgsz: int
    input_shape: tuple[int | str, ...]
    output_shape: tuple[int | str, ...]
    check_batch: int
    max_abs_diff: float
    max_abs_diff_boxes: float
    max_abs_diff_scores: float


def onnx_sidecar_path(path: str | Path) -> Path:
    """``NAME.onnx.json`` beside ``NAME.onnx``."""
    p = Path(path)
    return p.with_name(p.name + ".json")


def read_onnx_sidecar(path: str | Path) -> dict[str, Any]:
    """The sidecar of an exported ``NAME.onnx`` (given the ``.onnx`` path).

    Raises
    ------
    InputFileError
        It is missing, not JSON or not a damwatch ONNX sidecar.
    """
    return read_json_sidecar(
        onnx_sidecar_path(path), ONNX_FORMAT, "the ONNX file", "NAME.onnx.json next to NAME.onnx"
    )


# ---------------------------------------------------------------- the traced model


class _BatchedODConv2d(nn.Module):
    """An :class:`~damwatch.detect.layers.odconv.ODConv2d` (its parameters shared) whose
    per-sample convolution is a batched matrix product: ``(B, c1, H, W) → (B, c2, H', W')``.

    The input, scaled by the channel attention and zero-padded, is cut into its ``k²``
    shifted (and strided) views ``(B, c1, k², H'·W')``; each sample's kernel
    ``(c2, c1/g · k²)`` multiplies its views group by group. The same sums as the grouped
    convolution, in another order: equal up to float rounding, and free in ``B``.
    """

    def __init__(self, conv: ODConv2d) -> None:
        super().__init__()
        self.inner = conv

    def forward(self, x: Tensor) -> Tensor:
        """``(B, c1, H, W) → (B, c2, H', W')``; ``H``, ``W`` static (the graph's input size)."""
        c = self.inner
        channel, filt, spatial, kernel = c.attention(x)
        b, _, h, w = x.shape
        k, s, p, d, g = c.k, c.s, c.p, c.d, c.g
        weight = (spatial * kernel * c.weight.unsqueeze(0)).sum(dim=1)  # (B, c2, c1/g, k, k)
        h_out = (h + 2 * p - d * (k - 1) - 1) // s + 1
        w_out = (w + 2 * p - d * (k - 1) - 1) // s + 1
        padded = F.pad(x * channel, (p, p, p, p))
        views = [
            padded[:, :, i * d : i * d + s * (h_out - 1) + 1 : s, j * d : j * d + s * (w_out - 1) + 1 : s]
            for i in range(k)
            for j in range(k)
        ]
        cols = torch.stack(views, 2).reshape(b, g, (c.c1 // g) * k * k, h_out * w_out)
        kernels = weight.reshape(b, g, c.c2 // g, (c.c1 // g) * k * k)
        out = torch.matmul(kernels, cols).reshape(b, c.c2, h_out, w_out)
        return out * filt


def _swap_odconv(model: nn.Module) -> nn.Module:
    """Replace every ODConv2d inside ``model`` (in place) by its batched form."""
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, ODConv2d):
                setattr(parent, name, _BatchedODConv2d(child))
    return model


class _Exported(nn.Module):
    """What is traced: ``images (B, 3, S, S) → pred (B, 4 + nc, A)``, as
    :meth:`~damwatch.detect.model.DetectionModel.predict` (on a copy of the model with the
    batched ODConv) with the anchors of ``S`` as constants."""

    anchor_points: Tensor
    anchor_strides: Tensor

    def __init__(self, model: DetectionModel, imgsz: int) -> None:
        super().__init__()
        net = _swap_odconv(copy.deepcopy(model)).eval()
        assert isinstance(net, DetectionModel)
        self.net = net
        grids = [torch.empty(1, 0, imgsz // int(s), imgsz // int(s)) for s in net.head.stride]
        points, strides = make_anchors(grids, net.head.stride)  # (A, 2), (A, 1): only the maps' sizes count
        self.register_buffer("anchor_points", points.T.unsqueeze(0).contiguous())  # (1, 2, A)
        self.register_buffer("anchor_strides", strides.T.contiguous())  # (1, A)
        self.eval()

    def forward(self, images: Tensor) -> Tensor:
        """``(B, 3, S, S) → (B, 4 + nc, A)``; the steps of ``Detect.decode``."""
        head = self.net.head
        box, cls = head.split(self.net(images))
        xyxy = dist2bbox(head.dfl(box), self.anchor_points, dim=1)
        xywh = xyxy2xywh(xyxy.transpose(1, 2)).transpose(1, 2) * self.anchor_strides
        return torch.cat((xywh, cls.sigmoid()), 1)


@contextmanager
def _quiet_exporter() -> Iterator[None]:
    """Silence the exporter's notes that concern no damwatch model (torchvision ops it
    skips, a pytree deprecation inside torch)."""
    registration = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registration.level
    registration.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=FutureWarning, message=".*LeafSpec.*")
            yield
    finally:
        registration.setLevel(level)


def _trace(module: _Exported, imgsz: int, opset: int, dynamic_batch: bool) -> Any:
    """The ONNX ``ModelProto`` of ``module``, batch free or 1."""
    # an example batch of 2: torch.export would specialise a dimension seen as 1
    example = torch.zeros(2 if dynamic_batch else 1, 3, imgsz, imgsz)
    with _quiet_exporter():
        program = torch.onnx.export(
            module,
            (example,),
            dynamo=True,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            opset_version=opset,
            dynamic_shapes={"images": {0: "batch"}} if dynamic_batch else None,
            optimize=True,
            verbose=False,
        )
    assert program is not None  # returned whenever no file is given
    return program.model_proto


# ---------------------------------------------------------------- ONNX Runtime


def _session(model: str | Path | bytes, threads: int | None) -> Any:
    """An ONNX Runtime CPU session (``threads`` intra-op threads; ``None``: its default)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3  # errors only
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    if threads is not None:
        opts.intra_op_num_threads = threads
    source = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(source, sess_options=opts, providers=["CPUExecutionProvider"])


def _shape(value_info: Any) -> tuple[int | str, ...]:
    dims = value_info.type.tensor_type.shape.dim
    return tuple(dim.dim_value if dim.HasField("dim_value") else dim.dim_param for dim in dims)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def export_onnx(
    weights: Path,
    out: Path,
    *,
    imgsz: int | None = None,
    opset: int = DEFAULT_OPSET,
    dynamic_batch: bool = True,
    check_batch: int = 2,
    seed: int = 0,
) -> ExportResult:
    """Export a weights file's model to ONNX, check it, and write it with its sidecar.

    Parameters
    ----------
    weights
        ``NAME.safetensors`` with its ``NAME.json`` sidecar (loaded by
        :func:`~damwatch.detect.weights.load_model`: tensors only, no pickle).
    out
        The ``.onnx`` file to write; ``OUT.onnx.json`` is written beside it. Both are
        written (atomically) only once the graph has passed its checks.
    imgsz
        Input side ``S``, pixels: a multiple of the model's largest stride. ``None``: the
        weights' ``imgsz``.
    opset
        ONNX opset.
    dynamic_batch
        Leave the batch dimension free (``"batch"``); ``False``: fixed at 1.
    check_batch
        Images in the random batch (uniform 0–1, seeded by ``seed``) that ONNX Runtime
        and torch are compared on; 1 when the batch is fixed.
    seed
        Of that batch.

    Returns
    -------
    ExportResult
        The paths, shapes and the differences measured.

    Raises
    ------
    InputFileError
        The weights or their sidecar cannot be read.
    ConfigError
        ``out`` is not a ``.onnx`` path, the size is not a multiple of the largest stride,
        or the weights do not fit the model their sidecar names.
    ExportCheckError
        ONNX Runtime's output differs from torch's by more than :data:`SCORE_TOL` (scores)
        or :data:`BOX_RTOL` of the largest coordinate (boxes); nothing is written.
    """
    import onnx
    import onnxruntime as ort

    weights, out = Path(weights), Path(out)
    if out.suffix.lower() != ".onnx":
        raise ConfigError(f"{out}: the ONNX file's name must end in .onnx")
    if not weights.is_file():
        raise InputFileError(weights, "no such weights file (train one: damwatch detect train)")
    side = read_sidecar(weights)
    model = load_model(weights)
    train_imgsz = side.get("imgsz")
    size = imgsz if imgsz is not None else train_imgsz
    max_stride = int(model.stride.max().item())
    if not isinstance(size, int) or isinstance(size, bool) or size <= 0 or size % max_stride:
        where = "imgsz" if imgsz is not None else f"{weights}: the sidecar's imgsz"
        raise ConfigError(f"{where} must be a positive multiple of {max_stride} pixels, not {size!r}")
    batch = check_batch if dynamic_batch else 1
    if batch < 1:
        raise ConfigError(f"check_batch must be at least 1, not {check_batch}")

    proto = _trace(_Exported(model, size), size, opset, dynamic_batch)
    strides = [int(s) for s in model.stride.tolist()]
    meta = {
        "variant": model.variant,
        "scale": model.scale,
        "nc": model.nc,
        "imgsz": size,
        "strides": strides,
        "output": "xywh pixels then class scores, per anchor, before NMS",
    }
    if "names" in side:
        meta["names"] = side["names"]
    others = [p for p in proto.metadata_props if not p.key.startswith("damwatch.")]
    del proto.metadata_props[:]
    proto.metadata_props.extend(others)
    for key, value in meta.items():
        prop = proto.metadata_props.add()
        prop.key, prop.value = f"damwatch.{key}", json.dumps(value)
    onnx.checker.check_model(proto, full_check=True)
    blob = proto.SerializeToString()

    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(batch, 3, size, size, generator=gen)
    with torch.no_grad():
        want = model.predict(x).numpy()
    got = _session(blob, threads=torch.get_num_threads()).run([OUTPUT_NAME], {INPUT_NAME: x.numpy()})[0]
    if got.shape != want.shape:
        raise ExportCheckError(f"{out}: ONNX Runtime gave {got.shape}, torch {want.shape}")
    diff = np.abs(got - want)
    d_box, d_score = float(diff[:, :4].max()), float(diff[:, 4:].max())
    box_tol = BOX_RTOL * max(float(np.abs(want[:, :4]).max()), size)
    if not (d_score <= SCORE_TOL and d_box <= box_tol):
        raise ExportCheckError(
            f"{out}: the exported graph disagrees with torch (max |Δ| {d_box:.3g} px on boxes, "
            f"{d_score:.3g} on scores; tolerances {box_tol:.3g} px, {SCORE_TOL}); nothing written"
        )

    in_shape, out_shape = _shape(proto.graph.input[0]), _shape(proto.graph.output[0])
    doc = {
        "format": ONNX_FORMAT,
        **{k: v for k, v in meta.items() if k != "output"},
        "train_imgsz": train_imgsz,
        "box_loss": side.get("box_loss"),
        "input": {
            "name": INPUT_NAME,
            "shape": list(in_shape),
            "dtype": "float32",
            "meaning": "RGB, 0-1, letterboxed or tiled to imgsz",
        },
        "output": {
            "name": OUTPUT_NAME,
            "shape": list(out_shape),
            "dtype": "float32",
            "meaning": "per anchor: x, y, w, h (input pixels), then nc class scores (sigmoid); before NMS",
        },
        "weights": {"file": weights.name, "sha256": _sha256(weights)},
        "opset": opset,
        "torch": torch.__version__,
        "onnx": onnx.__version__,
        "onnxruntime": ort.__version__,
        "exporter": "torch.onnx.export(dynamo=True)",
        "check": {
            "batch": batch,
            "seed": seed,
            "max_abs_diff_boxes_px": d_box,
            "max_abs_diff_scores": d_score,
        },
    }
    with atomic_file(out) as fh:
        fh.write(blob)
    sidecar = onnx_sidecar_path(out)
    write_json_atomic(doc, sidecar)
    return ExportResult(
        onnx=out,
        sidecar=sidecar,
        imgsz=size,
        input_shape=in_shape,
        output_shape=out_shape,
        check_batch=batch,
        max_abs_diff=float(diff.max()),
        max_abs_diff_boxes=d_box,
        max_abs_diff_scores=d_score,
    )


class OnnxPredictor:
    """An exported model in ONNX Runtime (CPU) as a :data:`~damwatch.detect.sliced.Predictor`,
    like :class:`~damwatch.detect.predict.ModelPredictor`: ``(N, 3, S, S)`` batches (float,
    0–1; ``S`` the export's size) → per image ``(n, 6)`` detections ``x0, y0, x1, y1,
    score, class`` in input pixels, after damwatch's NMS.

    Parameters
    ----------
    path
        The ``.onnx`` file (:func:`export_onnx`'s; any graph with one ``(B, 3, S, S)``
        input and one ``(B, 4 + nc, A)`` output of the same meaning will do).
    conf_thres, iou_thres, max_det
        Of :func:`~damwatch.detect.nms.non_max_suppression`.
    threads
        ONNX Runtime's intra-op threads (``None``: its default, one per core).

    Attributes
    ----------
    imgsz
        ``(S, S)``: the input height and width the graph takes.
    batch
        The graph's fixed batch, or ``None`` where it is free (a larger call is run in
        chunks of the fixed batch).

    Raises
    ------
    InputFileError
        The file is missing or not a model ONNX Runtime can load.
    """

    def __init__(
        self,
        path: str | Path,
        conf_thres: float = 0.25,
        iou_thres: float = 0.7,
        max_det: int = 300,
        *,
        threads: int | None = None,
    ) -> None:
        from onnxruntime.capi import onnxruntime_pybind11_state as ort_errors

        self.path = Path(path)
        if not self.path.is_file():
            raise InputFileError(self.path, "no such ONNX file (write one: damwatch detect export)")
        load_errors = (
            ort_errors.Fail,
            ort_errors.InvalidProtobuf,
            ort_errors.InvalidGraph,
            ort_errors.InvalidArgument,
            ort_errors.NoSuchFile,
            ort_errors.RuntimeException,
        )
        try:
            self.session = _session(self.path, threads)
        except load_errors as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputFileError(self.path, f"not a model ONNX Runtime can load: {first}") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        shape = inputs[0].shape if len(inputs) == 1 else []
        if len(outputs) != 1 or len(shape) != 4 or not all(isinstance(v, int) for v in shape[1:]):
            raise InputFileError(
                self.path, "not a detector graph: expected one (B, 3, S, S) input and one output"
            )
        self.input_name, self.output_name = inputs[0].name, outputs[0].name
        self.imgsz: tuple[int, int] = (int(shape[2]), int(shape[3]))
        self.output_shape: tuple[int | str, ...] = tuple(outputs[0].shape)
        self.batch: int | None = shape[0] if isinstance(shape[0], int) else None
        self.conf_thres, self.iou_thres, self.max_det = conf_thres, iou_thres, max_det

    def raw(self, images: Tensor) -> Tensor:
        """The graph's output ``(N, 4 + nc, A)`` for ``(N, 3, S, S)`` (before NMS).

        Raises
        ------
        ConfigError
            The images are not ``(N, 3, S, S)`` at the export's size.
        """
        if images.ndim != 4 or tuple(images.shape[1:]) != (3, *self.imgsz):
            raise ConfigError(
                f"{self.path}: exported for (N, 3, {self.imgsz[0]}, {self.imgsz[1]}) inputs, called on "
                f"{tuple(images.shape)}; export at the size the images are cut to "
                "(damwatch detect export --imgsz, or the tile of sliced inference)"
            )
        arr = images.detach().to(device="cpu", dtype=torch.float32).contiguous().numpy()
        if len(arr) == 0:
            rest = [v if isinstance(v, int) else 0 for v in self.output_shape[1:]]
            return torch.zeros(0, *rest)
        step = self.batch or len(arr)
        parts = [
            self.session.run([self.output_name], {self.input_name: arr[i : i + step]})[0]
            for i in range(0, len(arr), step)
        ]
        return torch.from_numpy(np.concatenate(parts) if len(parts) > 1 else parts[0])

    def __call__(self, images: Tensor) -> list[Tensor]:
        """``(N, 3, S, S) → [(n_i, 6)]``."""
        return non_max_suppression(self.raw(images), self.conf_thres, self.iou_thres, max_det=self.max_det)
