"""The hand model's parameters (the full comparison, ``compare``, is still CLI-only)."""
from __future__ import annotations

import os
from typing import Dict, Optional

from . import _native


def params(path: Optional[os.PathLike | str] = None) -> Dict[str, dict]:
    """Every parameter of the hand parameter file ``path`` (default: the shipped defaults), in
    file order: key → ``{"value": float, "unit": str, "doc": str}`` (SI units, as
    ``modalflex hand params`` lists them)."""
    from . import FileError, InputError

    try:
        rows = _native.hand_params(None if path is None else os.fspath(path))
    except _native.NativeError as e:
        kind, message = e.args[0] if len(e.args) == 1 else e.args
        raise (FileError if kind == "file" else InputError)(message) from None
    return {k: {"value": v, "unit": u, "doc": d} for k, v, u, d in rows}
