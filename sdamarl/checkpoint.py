"""Checkpoint files that hold tensors and plain data only, loaded with ``weights_only=True``.

``torch.load(weights_only=False)`` unpickles arbitrary objects, i.e. runs code chosen by whoever
wrote the file. A checkpoint here holds only what ``torch.load(weights_only=True)`` accepts:
tensors, ``torch.Size`` / ``dtype`` / ``device``, ``str`` / ``bytes`` / ``int`` / ``float`` /
``bool`` / ``complex`` / ``None`` and ``dict`` / ``OrderedDict`` / ``list`` / ``tuple`` / ``set`` of
those (so ``nn.Module.state_dict()``, optimiser ``state_dict()`` and
``torchrl.checkpoint.GlobalRNGState().state_dict()`` go in as they are). Three more kinds are
encoded as marked plain dicts by :func:`save_checkpoint` and decoded back by
:func:`load_checkpoint`:

- a ``TensorDict`` (e.g. a collector's carried observation): its entries, batch size and device,
  nested TensorDicts keeping their own batch size (see :func:`tensordict_to_state`);
- a ``torch.Generator``: its device and state (a ByteTensor);
- a NumPy array or scalar: a tensor of the same values (and the NumPy dtype).

Anything else raises :class:`CheckpointContentError` at save time, naming the key path where it
sits (``state['learner']['optimisers']['actor']``), before anything is written.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import random
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import NonTensorStack, TensorDict, TensorDictBase, is_non_tensor
from torchrl.checkpoint import GlobalRNGState

__all__ = [
    "CHECKPOINT_NAME",
    "CheckpointContentError",
    "decode_state",
    "encode_state",
    "load_checkpoint",
    "rng_preserved",
    "rng_state",
    "save_checkpoint",
    "seed_everything",
    "set_rng_state",
    "tensordict_from_state",
    "tensordict_to_state",
]

#: File name of the checkpoint inside a run folder.
CHECKPOINT_NAME = "checkpoint.pt"
#: Key of the marker entry of an encoded TensorDict / generator / NumPy value.
TYPE_KEY = "__checkpoint_type__"
_KINDS = ("tensordict", "non_tensor", "generator", "ndarray", "numpy_scalar")
#: Exact types kept as they are (a subclass, e.g. an IntEnum, would be pickled as its class).
_SCALARS = (str, bytes, int, float, bool, complex, type(None), torch.dtype, torch.device, torch.Size)
_ALLOWED = (
    "tensors, TensorDicts, torch.Generator, NumPy arrays/scalars, dict/OrderedDict/list/tuple/set, "
    "str/bytes/int/float/bool/complex/None, torch.Size/dtype/device"
)


class CheckpointContentError(TypeError, ValueError):
    """A checkpoint holds (or would hold) an object that is not a tensor or plain data."""


def _where(path: str) -> str:
    return path or "state"


def _check_key(key: Any, path: str) -> None:
    ok = isinstance(key, (str, int, float, bool, type(None))) or (
        type(key) is tuple and all(isinstance(k, (str, int, float, bool, type(None))) for k in key)
    )
    if not ok:
        raise CheckpointContentError(
            f"cannot checkpoint {_where(path)}: key {key!r} of type {type(key).__name__}; "
            "allowed keys: str, int, float, bool, None or tuples of those"
        )


def _unsupported(obj: Any, path: str) -> CheckpointContentError:
    return CheckpointContentError(
        f"cannot checkpoint {_where(path)}: object of type {type(obj).__module__}.{type(obj).__qualname__}; "
        f"allowed: {_ALLOWED} (store its state_dict() instead)"
    )


def _encode(obj: Any, path: str) -> Any:
    if isinstance(obj, torch.Tensor):
        if type(obj) in (torch.Tensor, torch.nn.Parameter):
            return obj
        return obj.as_subclass(torch.Tensor)  # e.g. a MemoryMappedTensor: plain tensor, same data
    if isinstance(obj, (np.ndarray, np.generic)):  # before scalars: np.float64 subclasses float
        try:
            data = torch.from_numpy(np.array(obj, copy=True).reshape(np.shape(obj)))
        except TypeError:  # strings, objects, datetimes: no tensor dtype
            raise _unsupported(obj, path) from None
        kind = "ndarray" if isinstance(obj, np.ndarray) else "numpy_scalar"
        return {TYPE_KEY: kind, "dtype": obj.dtype.str, "data": data}
    if type(obj) in _SCALARS:
        return obj
    if isinstance(obj, TensorDictBase):
        return tensordict_to_state(obj, path)
    if isinstance(obj, torch.Generator):
        return {TYPE_KEY: "generator", "device": str(obj.device), "state": obj.get_state()}
    if type(obj) in (dict, OrderedDict):
        if TYPE_KEY in obj and obj[TYPE_KEY] not in _KINDS:  # an already encoded value passes
            raise CheckpointContentError(
                f"cannot checkpoint {_where(path)}: the key {TYPE_KEY!r} is reserved for {list(_KINDS)}"
            )
        out = type(obj)()
        for key, value in obj.items():
            _check_key(key, path)
            out[key] = _encode(value, f"{_where(path)}[{key!r}]")
        metadata = getattr(obj, "_metadata", None)  # nn.Module.state_dict versions
        if metadata is not None:
            out._metadata = _encode(metadata, f"{_where(path)}._metadata")
        return out
    if type(obj) in (list, tuple):
        return type(obj)(_encode(v, f"{_where(path)}[{i}]") for i, v in enumerate(obj))
    if type(obj) is set:
        return {_encode(v, f"{_where(path)}{{...}}") for v in obj}
    raise _unsupported(obj, path)


def encode_state(state: Any) -> Any:
    """``state`` as tensors and plain data only (what ``torch.load(weights_only=True)`` reads).

    Raises :class:`CheckpointContentError` naming the key path of the first other object."""
    return _encode(state, "")


def tensordict_to_state(td: TensorDictBase, path: str = "") -> dict[str, Any]:
    """A TensorDict as a plain dict: ``{"__checkpoint_type__": "tensordict", "batch_size",
    "device", "fields"}``; nested TensorDicts are encoded the same way (each keeps its batch size,
    e.g. ``("agents")`` ``[num_envs, n_agents]``); non-tensor entries keep their (plain) value."""
    fields: dict[str, Any] = {}
    for key in td.keys():
        value = td.get(key)
        where = f"{_where(path)}[{key!r}]"
        if isinstance(value, NonTensorStack):  # one value per item: no single plain value
            raise _unsupported(value, where)
        if is_non_tensor(value):
            fields[key] = {TYPE_KEY: "non_tensor", "data": _encode(value.data, where)}
        else:
            fields[key] = _encode(value, where)
    return {
        TYPE_KEY: "tensordict",
        "batch_size": list(td.batch_size),
        "device": None if td.device is None else str(td.device),
        "fields": fields,
    }


def tensordict_from_state(state: Mapping[str, Any], device: str | torch.device | None = None) -> TensorDict:
    """Inverse of :func:`tensordict_to_state`; ``device`` overrides the saved device."""
    if not isinstance(state, Mapping) or state.get(TYPE_KEY) != "tensordict":
        raise ValueError(f"not an encoded TensorDict: {type(state).__name__} without {TYPE_KEY}='tensordict'")
    dev = state["device"] if device is None or state["device"] is None else device
    td = TensorDict({}, batch_size=list(state["batch_size"]), device=dev)
    for key, value in state["fields"].items():
        if isinstance(value, Mapping) and value.get(TYPE_KEY) == "non_tensor":
            td.set_non_tensor(key, _decode(value["data"], device))
        else:
            td.set(key, _decode(value, device))
    return td


def _decode(obj: Any, device: str | torch.device | None) -> Any:
    if type(obj) in (dict, OrderedDict):
        kind = obj.get(TYPE_KEY)
        if kind == "tensordict":
            return tensordict_from_state(obj, device)
        if kind == "generator":
            gen = torch.Generator(device=obj["device"])  # a CUDA state does not fit a CPU generator
            gen.set_state(obj["state"].cpu())
            return gen
        if kind in ("ndarray", "numpy_scalar"):
            arr = obj["data"].cpu().numpy().astype(np.dtype(obj["dtype"]), copy=True)
            return arr if kind == "ndarray" else arr[()]
        out = type(obj)((k, _decode(v, device)) for k, v in obj.items())
        metadata = getattr(obj, "_metadata", None)
        if metadata is not None:
            out._metadata = metadata
        return out
    if type(obj) in (list, tuple):
        return type(obj)(_decode(v, device) for v in obj)
    return obj


def decode_state(state: Any, device: str | torch.device | None = None) -> Any:
    """Inverse of :func:`encode_state`: TensorDicts, generators and NumPy values back."""
    return _decode(state, device)


def save_checkpoint(path: str | Path, state: Mapping[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically: encoded first (an unsupported object raises
    :class:`CheckpointContentError` before anything is written), then ``torch.save`` to
    ``<path>.tmp``, flushed to disk, then ``os.replace``: a crash leaves the previous checkpoint or
    the new one, never half a file."""
    if not isinstance(state, Mapping):
        raise CheckpointContentError(f"a checkpoint state must be a mapping, got {type(state).__name__}")
    encoded = encode_state(dict(state))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as file:
            torch.save(encoded, file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device | None = None) -> dict[str, Any]:
    """Load a checkpoint file, or ``<folder>/checkpoint.pt`` when given a run folder.

    Uses ``torch.load(weights_only=True)``: a file holding any other object (a pickled class,
    a checkpoint written before this format) is refused with :class:`CheckpointContentError`
    and nothing in it is executed. ``map_location`` is passed to ``torch.load`` and also moves
    the decoded TensorDicts when it is a device (generators keep theirs).
    """
    path = Path(path)
    if path.is_dir():
        path = path / CHECKPOINT_NAME
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        raw = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        lines = [ln.strip() for ln in str(err).splitlines() if "Unsupported" in ln or "Weights only" in ln]
        reason = lines[-1] if lines else str(err).splitlines()[0]
        raise CheckpointContentError(
            f"refusing to load {path}: it holds objects other than tensors and plain data, and "
            f"unpickling them could run code from the file (torch.load weights_only=True: {reason}). "
            "Load it with torch.load(weights_only=False) only if you trust its source."
        ) from err
    return decode_state(raw, map_location if isinstance(map_location, (str, torch.device)) else None)


# ------------------------------------------------------------------------------------ RNG state
def seed_everything(seed: int) -> None:
    """Seed python ``random``, NumPy's global RNG and torch's global RNG."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - TorchRL samplers draw from the global RNG
    torch.manual_seed(seed)


def rng_state() -> dict[str, Any]:
    """Global RNG states: python, NumPy, torch CPU and every initialised CUDA device
    (``torchrl.checkpoint.GlobalRNGState``)."""
    return GlobalRNGState().state_dict()


def set_rng_state(state: Mapping[str, Any]) -> None:
    GlobalRNGState().load_state_dict(state)


@contextlib.contextmanager
def rng_preserved(*generators: torch.Generator) -> Iterator[None]:
    """Run the block and put every RNG back as it was: the global ones (python, NumPy, torch CPU and
    CUDA) and ``generators`` (e.g. a replay buffer's). What the block draws then leaves the rest
    of a run bit-identical (the SDA-MARL diagnostics use it)."""
    state, gens = rng_state(), [(g, g.get_state()) for g in generators]
    try:
        yield
    finally:
        set_rng_state(state)
        for g, st in gens:
            g.set_state(st)
