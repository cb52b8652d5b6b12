"""Content-addressed cache keys for damwatch tasks, and the serializer of their results.

A task's key hashes what decides its result and nothing else:

* every input file (``pathlib.Path`` arguments) by its *name and contents*, not its folder:
  a moved file still hits, a renamed one does not (a per-image result names its image);
* every other argument — pydantic params sections by their canonical JSON;
* the source of the modules the task's module imports, directly or not, within
  ``damwatch`` and ``tasks`` (its *import closure*, found statically): a change to any
  computation the task relies on re-runs it, a change elsewhere (the twin's textures,
  say) keeps the cached result. :mod:`damwatch.params` is left out
  (:data:`HASHED_AS_VALUES`): it only declares and validates the sections, and the key
  holds the validated values the task receives, so a changed default re-runs the task
  while a new stage's section does not invalidate every reconstruction.

Cached results are stored as plain JSON (:data:`RESULT_SERIALIZER`), never pickled, and
:func:`content_cache_key` refuses a stored record that names any other serializer before
Prefect reads it: Prefect decodes a record with the serializer the *record* names, not
the task's, so a pickle written into the result storage would otherwise be unpickled on
a cache hit. Prefect logs the refusal as an error computing the cache key and runs the
task afresh, without caching it, until the file is deleted. A record that is no JSON at
all (torn by a writer killed mid-way) is removed instead, and the task runs and caches
anew (:func:`check_stored_record`).
"""

from __future__ import annotations

import ast
import hashlib
import json
import logging
import threading
import time
from collections.abc import Callable
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

from prefect.filesystems import LocalFileSystem
from prefect.results import get_default_result_storage
from prefect.serializers import JSONSerializer
from pydantic import BaseModel

import damwatch
from damwatch.errors import DamwatchError

__all__ = [
    "RESULT_SERIALIZER",
    "UnsafeCacheRecordError",
    "cache_key_ignoring",
    "check_stored_record",
    "closure_hash",
    "code_hash",
    "content_cache_key",
    "file_hash",
    "import_closure",
    "imported_modules",
    "task_cache_key",
    "value_hash",
]

_LOG = logging.getLogger(__name__)
_CHUNK = 1 << 20
_RACY_NS = 2_000_000_000  # files changed in the last 2 s are hashed afresh (as git does)

#: Top-level packages whose modules belong to a task's code; third-party ones do not.
OWN_PACKAGES = ("damwatch", "tasks")
#: Modules never in a closure: the key holds what they produce (validated params values).
HASHED_AS_VALUES = frozenset({"damwatch.params"})
#: The folder holding ``damwatch/`` and ``tasks/`` (the repository root, when installed -e).
SOURCE_ROOT = Path(damwatch.__file__).resolve().parent.parent

#: Plain stdlib JSON both ways: no ``__class__`` hooks that import names found in the file.
#: Strict too: ``NaN`` is refused when written (it is no JSON).
RESULT_SERIALIZER: JSONSerializer[Any] = JSONSerializer(
    object_encoder=None, object_decoder=None, dumps_kwargs={"allow_nan": False}
)


class UnsafeCacheRecordError(DamwatchError):
    """A stored task result names a serializer other than plain JSON."""


def file_hash(path: Path) -> str:
    """SHA-256 of a file's bytes, or of a folder's files (relative names and bytes)."""
    if path.is_dir():
        h = hashlib.sha256()
        for p in sorted(q for q in path.rglob("*") if q.is_file()):
            h.update(p.relative_to(path).as_posix().encode())
            h.update(bytes.fromhex(file_hash(p)))
        return h.hexdigest()
    if not path.exists():
        return "missing:" + hashlib.sha256(str(path).encode()).hexdigest()
    st = path.stat()
    if time.time_ns() - st.st_mtime_ns < _RACY_NS:  # may still change within the same timestamp
        return _bytes_hash.__wrapped__(path, st.st_size, st.st_mtime_ns)
    return _bytes_hash(path.resolve(), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=65536)
def _bytes_hash(path: Path, size: int, mtime_ns: int) -> str:
    """Hash of a file's bytes, remembered by path, size and modification time: a flight's
    images are read once per process, though both a cache key and a work folder need them."""
    del size, mtime_ns  # part of the cache key only
    h = hashlib.sha256()
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _module_file(name: str, root: Path) -> Path | None:
    """``a.b`` → ``ROOT/a/b.py`` or ``ROOT/a/b/__init__.py``; ``None`` when neither exists."""
    base = root.joinpath(*name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def imported_modules(path: Path, name: str) -> set[str]:
    """Every module an ``import`` or ``from … import`` anywhere in ``path`` may load.

    Imports inside functions and ``if TYPE_CHECKING:`` blocks count too (they may run);
    ``from a import b`` names both ``a`` and ``a.b`` (``b`` may be a submodule), and
    relative imports are resolved against the module's package.
    """
    tree = ast.parse(path.read_bytes(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                if node.level - 1 >= len(parts):
                    continue  # beyond the top-level package: Python would refuse it too
                anchor = ".".join(parts[: len(parts) - (node.level - 1)])
                base = f"{anchor}.{node.module}" if node.module else anchor
            else:
                base = node.module or ""
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
    return found


def import_closure(
    module: str, root: Path = SOURCE_ROOT, packages: tuple[str, ...] = OWN_PACKAGES
) -> dict[str, Path]:
    """The modules of ``packages`` that importing ``module`` may load, with their files.

    A static walk (no module is imported): ``module``'s ``import`` statements, theirs, and
    so on; importing ``a.b.c`` runs ``a/__init__.py`` and ``a/b/__init__.py`` too, so every
    parent package is in. Names that are attributes, not modules (``from m import f``), and
    third-party modules and :data:`HASHED_AS_VALUES` are dropped.
    ``importlib.import_module`` with a computed name is not seen (damwatch has none).

    Parameters
    ----------
    module
        Dotted module name, e.g. ``"tasks.sfm"``.
    root
        The folder holding the packages' folders.

    Returns
    -------
    dict
        Module name → source file, sorted by name.
    """
    seen: dict[str, Path] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        parts = name.split(".")
        if name in seen or parts[0] not in packages or name in HASHED_AS_VALUES:
            continue
        path = _module_file(name, root)
        if path is None:
            continue
        seen[name] = path
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages
        todo.extend(imported_modules(path, name))
    return dict(sorted(seen.items()))


def closure_hash(module: str, root: Path = SOURCE_ROOT, packages: tuple[str, ...] = OWN_PACKAGES) -> str:
    """SHA-256 over the source of :func:`import_closure` (module names and bytes)."""
    h = hashlib.sha256()
    for name, path in import_closure(module, root, packages).items():
        h.update(name.encode() + b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


_CLOSURE_LOCK = threading.Lock()


@cache
def code_hash(module: str, packages: tuple[str, ...] = OWN_PACKAGES) -> str:
    """:func:`closure_hash` of an installed module, computed once per process.

    Raises
    ------
    DamwatchError
        ``module``'s own file is not under :data:`SOURCE_ROOT` (the key would miss it).
    """
    if _module_file(module, SOURCE_ROOT) is None:
        raise DamwatchError(f"{module}: no source under {SOURCE_ROOT}; its cache key cannot hash its code")
    with _CLOSURE_LOCK:  # tasks mapped over threads key at once; Python 3.11's ast is not thread-safe
        return closure_hash(module, packages=packages)


def value_hash(value: Any) -> str:
    """Stable hash of one task argument: a file by its name and content (a per-image result
    names its image, so two files of the same bytes are two results), a folder by its
    files' relative names and contents, anything else by its JSON."""
    if isinstance(value, Path):
        if value.is_file():
            return f"file:{value.name}:" + file_hash(value)
        return "file:" + file_hash(value)
    if isinstance(value, BaseModel):
        return "params:" + hashlib.sha256(value.model_dump_json().encode()).hexdigest()
    return "value:" + hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()


def task_cache_key(task_name: str, code: str, parameters: dict[str, Any]) -> str:
    """The key of one call: task name, code hash and argument hashes."""
    h = hashlib.sha256()
    h.update(task_name.encode())
    h.update(code.encode())
    for name in sorted(parameters):
        h.update(name.encode())
        h.update(value_hash(parameters[name]).encode())
    return f"{task_name}-{h.hexdigest()}"


def content_cache_key(context: Any, parameters: dict[str, Any]) -> str:
    """Prefect ``cache_key_fn``: :func:`task_cache_key` over the task module's closure.

    Before Prefect looks the key up, a record already stored under it must be plain JSON
    (:func:`check_stored_record`).
    """
    key = task_cache_key(context.task.name, code_hash(context.task.fn.__module__), parameters)
    _check_record_of(context, key)
    return key


def cache_key_ignoring(*names: str) -> Callable[[Any, dict[str, Any]], str]:
    """:func:`content_cache_key` without the arguments ``names`` (where a task writes, say)."""

    def key_fn(context: Any, parameters: dict[str, Any]) -> str:
        return content_cache_key(context, {k: v for k, v in parameters.items() if k not in names})

    return key_fn


def _check_record_of(context: Any, key: str) -> None:
    """:func:`check_stored_record` on the file Prefect's result storage keeps ``key`` in.

    Only a local folder can be checked; any other storage is refused (no caching) rather
    than trusted.
    """
    store = context.result_store
    storage = store.result_storage if store.result_storage is not None else get_default_result_storage()
    if store.metadata_storage is not None or not isinstance(storage, LocalFileSystem):
        raise UnsafeCacheRecordError(
            f"result storage {storage!r}: damwatch checks cached task results only in a local "
            "folder (PREFECT_LOCAL_STORAGE_PATH); this task runs uncached"
        )
    check_stored_record(Path(storage.basepath or ".").expanduser().resolve() / key)


def check_stored_record(path: Path) -> None:
    """Refuse a stored result record whose serializer is not :data:`RESULT_SERIALIZER`.

    A file that is no JSON at all is a record torn by a writer killed mid-way (Prefect
    writes records in place): it is removed and logged, so that the task runs afresh and
    stores a whole one, as if nothing had been stored. Nothing in it is read.

    Raises
    ------
    UnsafeCacheRecordError
        The file is a JSON document but no record, or names another serializer
        (``pickle``, or JSON with decoder hooks that import names from the file).
    """
    if not path.is_file():
        return
    want = RESULT_SERIALIZER.model_dump()
    try:
        record = json.loads(path.read_bytes())
    except ValueError:  # no JSON at all: torn by a killed writer (or raw bytes planted)
        _LOG.warning("%s: a cached task result cut short (not JSON); removed, the task runs afresh", path)
        path.unlink(missing_ok=True)
        return
    try:
        serializer = record["metadata"]["serializer"]
    except (KeyError, TypeError):
        serializer = None
    if serializer != want:
        raise UnsafeCacheRecordError(
            f"{path}: this cached task result is not stored as plain JSON "
            f"(serializer {serializer!r}); it was not written by this damwatch and is not read. "
            "Delete the file (or the result storage folder) to recompute it."
        )
