"""Checkpoint files: atomic writes, tolerant reads, clear errors (one role: file I/O).

A checkpoint is a ``torch.save`` of a plain dict of tensors, numbers, strings and lists, so it
loads with ``weights_only=True`` (no pickled code runs on load). :func:`read_arrays` reads the
same file without torch, tensors as numpy arrays (what a pilot that only flies needs:
agent/pilots/policy.py). The learner's own state comes
from :meth:`agent.learner.ddpg.DDPG.state_dict`; the trainer adds an ``extra`` dict (task, observation
statistics, counters, what trained it).

Formats: ``quadsitl-ddpg/1`` (DDPG only, before TD3 and n-step returns), ``quadsitl-ddpg/2``
(TD3's second critic, n-step discounts in the replay) and ``quadsitl-ddpg/3`` (this one: the
networks as /2 wrote them, one nn.Linear network per name; the optimizers' states in the layout
of the stacked critics, agent/learner/networks.py). Older files still load: their missing keys
take the values that reproduce the old learner (one critic, 1-step targets), their per-critic
Adam states are stacked as they load.
"""
from __future__ import annotations

import collections
import contextlib
import os
import pickle
import signal
import tempfile
import threading
import zipfile
from pathlib import Path

import numpy as np


CHECKPOINT_FORMAT = "quadsitl-ddpg/3"
READABLE_FORMATS = ("quadsitl-ddpg/1", "quadsitl-ddpg/2", CHECKPOINT_FORMAT)


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used: missing, corrupt, truncated or incompatible (names the file)."""


@contextlib.contextmanager
def interrupts_deferred():
    """SIGINT and SIGTERM held back (recorded, not lost) while the block runs, then delivered.

    agent-train turns both into KeyboardInterrupt; raised inside ``torch.save`` it left torch's
    zip writer broken, so the checkpoint written on the way out failed too (seen: a SIGTERM
    during the periodic last.pt). Python runs signal handlers on the main thread only, so the
    handlers are swapped there for the length of the block (a signal mask would not do: the
    kernel hands a process signal to any thread that does not block it).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in held}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if pending:                                    # the first one, as it would have come
            handler = old[pending[0]]
            if callable(handler):
                handler(pending[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(pending[0])


def write_atomic(state: dict, path: str | os.PathLike) -> None:
    """``torch.save(state)`` to a temp file in the same folder, fsync, then rename over ``path``:
    a kill at any moment leaves either the previous file or the new one, whole; Ctrl-C or SIGTERM
    during the write take effect after it (:func:`interrupts_deferred`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with interrupts_deferred():
        _write(state, path)


def _write(state: dict, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            import torch          # here: agent-fly imports this module before torch
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read(path: str | os.PathLike) -> dict:
    """The checkpoint's contents; CheckpointError naming the file if it is missing, corrupt,
    truncated or not one of ours."""
    try:
        import torch
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:   # torch raises RuntimeError, pickle/EOF/zip errors for damaged files
        raise _unreadable(path, e) from None
    return _ours(state, path)


def _unreadable(path, e: Exception) -> CheckpointError:
    if isinstance(e, FileNotFoundError):
        return CheckpointError(f"{path}: checkpoint file not found")
    return CheckpointError(f"{path}: not a readable DDPG checkpoint (corrupt or truncated): "
                           f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")


def _ours(state, path) -> dict:
    if not isinstance(state, dict) or state.get("format") not in READABLE_FORMATS:
        raise CheckpointError(f"{path}: not a DDPG checkpoint (no '{CHECKPOINT_FORMAT}' format tag)")
    return state


# torch's storage classes in a checkpoint's pickle, by the numpy dtype of their bytes
_STORAGE_DTYPES = {"DoubleStorage": np.float64, "FloatStorage": np.float32, "HalfStorage": np.float16,
                   "LongStorage": np.int64, "IntStorage": np.int32, "ShortStorage": np.int16,
                   "CharStorage": np.int8, "ByteStorage": np.uint8, "BoolStorage": np.bool_}


def _rebuild_array(storage, offset, size, stride, *_):
    """torch._utils._rebuild_tensor_v2 for numpy: the strided view of ``storage``, copied."""
    itemsize = storage.dtype.itemsize
    if not size:
        return storage[offset:offset + 1].reshape(()).copy()
    return np.lib.stride_tricks.as_strided(storage[offset:], shape=tuple(size),
                                           strides=tuple(s * itemsize for s in stride)).copy()


class _ArrayUnpickler(pickle.Unpickler):
    """The pickle of a ``torch.save`` zip file, with tensors rebuilt as numpy arrays. Like
    ``weights_only=True`` it allows no global but these few, so no pickled code runs."""

    def __init__(self, file, archive: zipfile.ZipFile, prefix: str):
        super().__init__(file)
        self.archive, self.prefix = archive, prefix

    def find_class(self, module, name):
        if module == "collections" and name == "OrderedDict":
            return collections.OrderedDict
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_array
        if module == "torch" and name in _STORAGE_DTYPES:
            return _STORAGE_DTYPES[name]
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed in a checkpoint")

    def persistent_load(self, pid):
        kind, dtype, key, _location, numel = pid          # ("storage", storage class, key, device, numel)
        if kind != "storage" or not isinstance(dtype, type):
            raise pickle.UnpicklingError(f"unknown persistent id {pid!r}")
        data = self.archive.read(f"{self.prefix}data/{key}")
        return np.frombuffer(data, dtype=np.dtype(dtype).newbyteorder("<"), count=int(numel))


def read_arrays(path: str | os.PathLike) -> dict:
    """:func:`read` without torch: the same contents, every tensor a numpy array."""
    try:
        with zipfile.ZipFile(path) as archive:
            pkl = next(n for n in archive.namelist() if n.endswith("data.pkl"))
            prefix = pkl[:-len("data.pkl")]
            if prefix + "byteorder" in archive.namelist() and archive.read(prefix + "byteorder") != b"little":
                raise ValueError("big-endian checkpoint")
            with archive.open(pkl) as f:
                state = _ArrayUnpickler(f, archive, prefix).load()
    except Exception as e:   # zip, pickle, EOF and lookup errors for damaged files
        raise _unreadable(path, e) from None
    return _ours(state, path)
