"""A learner's state as a file: :meth:`Learner.save` / :meth:`Learner.load`, no pickle.

The file is a NumPy ``.npz`` archive (a zip of ``.npy`` arrays, readable from any language with
an ``.npy`` reader) holding:

* ``header``: a ``uint8`` array, the UTF-8 text of a JSON object
  ``{"format": "ppssa-learner-state", "version": 1, "learner": NAME, "state": TREE}``;
* ``a0``, ``a1``, ...: every numeric or boolean array of the state (never an object array: the
  archive is read with ``allow_pickle=False``).

``TREE`` is :meth:`Learner.state_dict` as JSON, with these values spelled out so that the round
trip is exact:

=====================================  ===============================================
in the state                           in ``TREE``
=====================================  ===============================================
``numpy.ndarray``                      ``{"__array__": "a3"}`` (the archive's entry)
NumPy scalar (``np.int64(5)``)         ``{"__scalar__": "a4"}`` (a 0-d entry)
``tuple``                              ``{"__tuple__": [...]}``
a dict with a non-string key           ``{"__dict__": [[key, value], ...]}``
``nan``, ``inf``, ``-inf``             ``{"__float__": "nan"}`` (JSON has none)
=====================================  ===============================================

The NumPy generator's state (``bit_generator.state``, a dict of integers) is plain JSON. A state
holding anything else (``bytes``, objects) cannot be written: :func:`write_state` names the key.
Reading checks the format and version and that the file is for the learner it is loaded into;
the learner's own :meth:`~Learner.load_state_dict` then validates the contents. Every refusal is
one ``ValueError`` line naming the file.
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FORMAT", "VERSION", "read_state", "write_state"]

FORMAT = "ppssa-learner-state"
VERSION = 1
_MARKERS = ("__array__", "__scalar__", "__tuple__", "__dict__", "__float__")


def write_state(path: str | Path, learner_name: str, state: dict[str, Any]) -> Path:
    """Write ``state`` (a ``state_dict()``) of the learner named ``learner_name`` to ``path``
    (``.npz`` appended when missing, as :func:`numpy.savez` does); returns the path written."""
    arrays: dict[str, np.ndarray] = {}
    tree = _encode(state, arrays, "state")
    header = json.dumps({"format": FORMAT, "version": VERSION, "learner": learner_name, "state": tree},
                        allow_nan=False, sort_keys=True)
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    np.savez(path, header=np.frombuffer(header.encode("utf-8"), dtype=np.uint8), **arrays)
    return path


def read_state(path: str | Path, learner_name: str | None = None) -> dict[str, Any]:
    """The state stored in ``path`` by :func:`write_state`; ``ValueError`` (one line naming the
    file) for a file that is not one, of another format version, or (with ``learner_name``) of
    another learner."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{str(path)!r} is not a file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            if "header" not in archive.files:
                raise ValueError("it has no 'header' entry")
            header = json.loads(bytes(archive["header"].astype(np.uint8, casting="no")).decode("utf-8"))
            if not isinstance(header, dict) or header.get("format") != FORMAT:
                raise ValueError(f"its header is not a {FORMAT!r} header")
            if header.get("version") != VERSION:
                raise ValueError(f"it is version {header.get('version')!r} of the format; this PPSSA reads "
                                 f"version {VERSION}")
            if learner_name is not None and header.get("learner") != learner_name:
                raise ValueError(f"it holds the state of learner {header.get('learner')!r}, not of {learner_name!r}")
            arrays = {name: archive[name] for name in archive.files if name != "header"}
            return _decode(header.get("state"), arrays)
    except ValueError as error:
        raise ValueError(f"{str(path)!r} is not a PPSSA learner state file: {error}") from None
    except (OSError, zipfile.BadZipFile, EOFError, KeyError, TypeError, UnicodeDecodeError) as error:
        raise ValueError(f"{str(path)!r} is not a PPSSA learner state file ({type(error).__name__}: "
                         f"{str(error).splitlines()[0] if str(error) else 'unreadable'})") from None


def _encode(value: Any, arrays: dict[str, np.ndarray], where: str) -> Any:
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise ValueError(f"{where} is an object array; the state file holds numeric arrays only")
        key = f"a{len(arrays)}"
        arrays[key] = value
        return {"__array__": key}
    if isinstance(value, np.generic):
        return {"__scalar__": _encode(np.asarray(value), arrays, where)["__array__"]}
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else {"__float__": repr(value)}
    if isinstance(value, (list, tuple)):
        items = [_encode(v, arrays, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if isinstance(value, list) else {"__tuple__": items}
    if isinstance(value, dict):
        if all(isinstance(k, str) for k in value) and not any(k in _MARKERS for k in value):
            return {k: _encode(v, arrays, f"{where}[{k!r}]") for k, v in value.items()}
        return {"__dict__": [[_encode(k, arrays, f"{where} key"), _encode(v, arrays, f"{where}[{k!r}]")]
                             for k, v in value.items()]}
    raise ValueError(f"{where} is {type(value).__name__}, which the state file cannot hold "
                     "(it holds JSON values and numeric arrays, never pickles)")


def _decode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(value, list):
        return [_decode(v, arrays) for v in value]
    if not isinstance(value, dict):
        return value
    if len(value) == 1:
        (marker, content), = value.items()
        if marker == "__array__":
            return arrays[content].copy()
        if marker == "__scalar__":
            return arrays[content][()]
        if marker == "__tuple__":
            return tuple(_decode(v, arrays) for v in content)
        if marker == "__dict__":
            return {_hashable(_decode(k, arrays)): _decode(v, arrays) for k, v in content}
        if marker == "__float__":
            if content not in ("nan", "inf", "-inf"):
                raise ValueError(f"bad float {content!r}")
            return float(content)
    return {k: _decode(v, arrays) for k, v in value.items()}


def _hashable(key: Any) -> Any:
    if isinstance(key, list):
        raise ValueError("a dict key is a list")
    return key
