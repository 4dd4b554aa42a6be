"""Checkpoints shared by BC, PPO and evaluation (docs/CONTRACTS.md, "Checkpoints").

A checkpoint is one file written by `torch.save` of a plain dict that `torch.load(...,
weights_only=True)` can read back without unpickling any Python object:

    {"format": "expertad-checkpoint",
     "schema_version": 3,
     "tensors": {...},        # nested dicts of tensors (model / optimiser state dicts, RNG states)
     "meta": "<JSON string>"} # schema_version, kind, model_kind, model_cfg, obs_spec, counters, config

Writing is atomic: the payload goes to a temporary file in the destination folder, is flushed and
fsync'ed, then `os.replace`d over the target, so a crash mid-write leaves the previous file intact.

RNG states are stored so that a resumed run continues bit-for-bit: torch's as its ByteTensor,
numpy's MT19937 key as an int64 tensor plus its position/gauss fields, Python's `random` state as
an int64 tensor plus its version / gauss_next fields.
"""

from __future__ import annotations

import json
import os
import pickle
import random
import signal
import tempfile
import threading
import zipfile
from pathlib import Path
from contextlib import contextmanager
from typing import Any, Iterator, Mapping

import numpy as np
import torch

from expertad.errors import InputError

__all__ = [
    "CHECKPOINT_FORMAT",
    "SCHEMA_VERSION",
    "MODEL_CFG_ADDED",
    "read_model_cfg",
    "CheckpointError",
    "save_checkpoint",
    "signals_deferred",
    "load_checkpoint",
    "atomic_torch_save",
    "load_tensor_file",
    "get_rng_state",
    "set_rng_state",
]

CHECKPOINT_FORMAT = "expertad-checkpoint"
# 2: Expert-ADS with the prediction / perception heads and meaningful sparse patterns (issue 12); the
#    weights of a version-1 model do not fit it, so a version-1 file is refused with both versions named.
# 3: the value head carries its PopArt target statistics (expertad/heads.py ValueHead buffers).
SCHEMA_VERSION = 3
REQUIRED_META = ("schema_version", "kind", "model_kind", "model_cfg", "obs_spec", "counters", "config")
# ModelConfig fields added within schema 3, with the value that describes every file written before
# the field existed (the model those files hold); read_model_cfg fills them in.
# 2026-12-20: the paper's embedding became the default; 2026-12-21: the expert's FFN got a switch
# (`expert_ffn`, still on by default)
MODEL_CFG_ADDED = {"expert_token_mlp": True, "expert_ffn": True}
KINDS = ("bc", "ppo")
MODEL_KINDS = ("expert", "dense")


class CheckpointError(InputError):
    """A checkpoint that cannot be used; the message names the file and the problem (one line)."""


def _check_tensors(obj: Any, where: str, path: Path) -> None:
    """Only what weights_only can load: tensors, numbers, strings, None, and containers of them."""
    if isinstance(obj, torch.Tensor) or obj is None or isinstance(obj, (bool, int, float, str)):
        return
    if isinstance(obj, Mapping):
        for key, value in obj.items():
            if not isinstance(key, (str, int)):
                raise CheckpointError(f"{path}: cannot save key {key!r} at {where} (expected str or int keys)")
            _check_tensors(value, f"{where}.{key}", path)
        return
    if isinstance(obj, (list, tuple)):
        for i, value in enumerate(obj):
            _check_tensors(value, f"{where}[{i}]", path)
        return
    raise CheckpointError(
        f"{path}: cannot save {type(obj).__name__} at {where} (expected tensors, numbers, strings or containers)"
    )


def save_checkpoint(path: str | os.PathLike, tensors: Mapping[str, Any], meta: Mapping[str, Any]) -> Path:
    """Write `tensors` and `meta` to `path` atomically; returns the path.

    `meta` must hold REQUIRED_META and be JSON-serialisable (it is stored as a JSON string);
    `schema_version` is filled in if absent.
    """
    path = Path(path)
    meta = dict(meta)
    meta.setdefault("schema_version", SCHEMA_VERSION)
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise CheckpointError(f"{path}: meta lacks {', '.join(missing)} (required: {', '.join(REQUIRED_META)})")
    if meta["kind"] not in KINDS:
        raise CheckpointError(f"{path}: meta kind={meta['kind']!r}, expected one of {KINDS}")
    if meta["model_kind"] not in MODEL_KINDS:
        raise CheckpointError(f"{path}: meta model_kind={meta['model_kind']!r}, expected one of {MODEL_KINDS}")
    try:
        meta_json = json.dumps(meta, sort_keys=True)
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: meta is not JSON-serialisable ({err})") from None
    _check_tensors(tensors, "tensors", path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "schema_version": int(meta["schema_version"]),
        "tensors": dict(tensors),
        "meta": meta_json,
    }
    atomic_torch_save(payload, path)
    return path


@contextmanager
def signals_deferred(signums: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Hold Ctrl-C / SIGTERM back for the duration of the block, then deliver them to the handlers
    that were installed before (main thread only; elsewhere a no-op, signals only reach the main thread).

    torch's zip writer turns a KeyboardInterrupt raised inside `torch.save` into a RuntimeError
    ("unexpected pos ..."), so a Ctrl-C landing in a periodic checkpoint would not reach the trainer's
    Ctrl-C handling (final checkpoint, exit 130). A save takes milliseconds; the signal waits for it.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {s: signal.getsignal(s) for s in signums}
    for s in signums:
        signal.signal(s, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for signum in dict.fromkeys(caught):  # each signal once, in arrival order
            signal.raise_signal(signum)


def atomic_torch_save(payload: Any, path: str | os.PathLike) -> Path:
    """`torch.save(payload)` to a temporary file beside `path`, fsync, then `os.replace`: a crash
    mid-write leaves the previous file intact and no temporary file behind. Ctrl-C / SIGTERM during
    the write are delivered after it (`signals_deferred`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with signals_deferred():  # the file is whole and in place before a Ctrl-C is raised
            with os.fdopen(fd, "wb") as f:
                torch.save(payload, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
    except BaseException:
        # Also on KeyboardInterrupt: never leave half-written temporary files behind.
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def load_tensor_file(path: str | os.PathLike, map_location: str | torch.device = "cpu", what: str = "tensor file") -> Any:
    """`torch.load(weights_only=True)` of a file of tensors and plain containers; CheckpointError names the file."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: {what} file not found")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a file (expected a {what} written by this project)")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        raise CheckpointError(f"{path}: not loadable with weights_only=True ({_first_sentence(err)})") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError) as err:
        raise CheckpointError(f"{path}: truncated or not a {what} ({_first_sentence(err)})") from None


def _first_sentence(err: BaseException) -> str:
    text = " ".join(str(err).split())
    if not text:
        return type(err).__name__
    cut = text.find(". ", 20)
    return text[: cut if cut > 0 else 160][:160]


def load_checkpoint(
    path: str | os.PathLike,
    *,
    model_kind: str | None = None,
    kind: str | None = None,
    map_location: str | torch.device = "cpu",
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a checkpoint with `torch.load(weights_only=True)` -> (tensors, meta).

    `model_kind` / `kind`, when given, are checked against the file's meta ("expert"|"dense",
    "bc"|"ppo"). Every problem raises CheckpointError naming the file.
    """
    path = Path(path)
    payload = load_tensor_file(path, map_location, what="checkpoint")
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not an expertad checkpoint (no format={CHECKPOINT_FORMAT!r} marker)")
    version = payload.get("schema_version")
    if version != SCHEMA_VERSION:
        raise CheckpointError(f"{path}: schema_version={version!r}, this code reads schema_version={SCHEMA_VERSION} "
                              f"(retrain, or evaluate it with the release that wrote it)")
    try:
        meta = json.loads(payload["meta"])
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: meta is missing or not valid JSON ({err})") from None
    tensors = payload.get("tensors")
    if not isinstance(meta, dict) or not isinstance(tensors, dict):
        raise CheckpointError(f"{path}: wrong schema (meta and tensors must be dicts)")
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise CheckpointError(f"{path}: wrong schema, meta lacks {', '.join(missing)}")
    if isinstance(meta["model_cfg"], dict):
        meta["model_cfg"] = read_model_cfg(meta["model_cfg"])
    if model_kind is not None and meta["model_kind"] != model_kind:
        raise CheckpointError(f"{path}: checkpoint holds model_kind={meta['model_kind']!r}, expected {model_kind!r}")
    if kind is not None and meta["kind"] != kind:
        raise CheckpointError(f"{path}: checkpoint kind={meta['kind']!r}, expected {kind!r}")
    return tensors, meta


def read_model_cfg(model_cfg: Mapping[str, Any]) -> dict[str, Any]:
    """A checkpoint's stored model config with the fields added since it was written filled in
    (MODEL_CFG_ADDED): a file from before `expert_token_mlp` / `expert_ffn` existed holds the expert
    with the token MLP / the query FFN."""
    return {**MODEL_CFG_ADDED, **dict(model_cfg)}


# ---------------------------------------------------------------------------------------------
# RNG states as tensors (weights_only-loadable)


def get_rng_state() -> dict[str, Any]:
    """torch, numpy and Python RNG states as tensors and plain numbers."""
    np_name, np_key, np_pos, np_has_gauss, np_gauss = np.random.get_state()
    py_version, py_internal, py_gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy_key": torch.from_numpy(np.asarray(np_key, dtype=np.int64)),
        "numpy_meta": [str(np_name), int(np_pos), int(np_has_gauss), float(np_gauss)],
        "python_internal": torch.tensor(py_internal, dtype=torch.int64),
        "python_meta": [int(py_version), py_gauss if py_gauss is None else float(py_gauss)],
    }


def set_rng_state(state: Mapping[str, Any]) -> None:
    """Restore what get_rng_state returned."""
    torch.set_rng_state(state["torch"])
    name, pos, has_gauss, gauss = state["numpy_meta"]
    np.random.set_state((name, state["numpy_key"].numpy().astype(np.uint32), int(pos), int(has_gauss), float(gauss)))
    version, gauss_next = state["python_meta"]
    random.setstate((int(version), tuple(int(x) for x in state["python_internal"].tolist()), gauss_next))
