"""The hand model: its parameter table (``params``) and the rigid-versus-flexible comparison
on a single-finger impedance rig (``compare``), as ``modalflex hand params`` and
``modalflex compare`` give them. SI units; frequencies in Hz; impedances in N·s/m."""
from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Union

import numpy as np

from . import _native

PathLike = Union[str, "os.PathLike[str]"]


def _raise(e: "_native.NativeError"):
    from . import FileError, InputError

    kind, message = e.args[0] if len(e.args) == 1 else e.args
    raise (FileError if kind == "file" else InputError)(message) from None


def params(path: Optional[PathLike] = None) -> Dict[str, dict]:
    """Every parameter of the hand parameter file ``path`` (default: the shipped defaults), in
    file order: key → ``{"value": float, "unit": str, "doc": str}`` (SI units, as
    ``modalflex hand params`` lists them)."""
    try:
        rows = _native.hand_params(None if path is None else os.fspath(path))
    except _native.NativeError as e:
        _raise(e)
    return {k: {"value": v, "unit": u, "doc": d} for k, v, u, d in rows}


@dataclass
class Comparison:
    """What :func:`compare` produced.

    - ``freq_hz``: (n,) float64, Hz — the sweep (``rig.f_min`` … ``rig.f_max`` by
      ``rig.f_step``);
    - ``impedance``: variant name (``"rigid"``, ``"flexible"``) → (n,) complex128, the
      driving-point mechanical impedance at the handle in N·s/m;
    - ``summary``: the dict ``modalflex compare`` writes as ``summary.json`` (resonances,
      DOFs, modes kept, statics, timings; ``errors`` with ``data``; ``truncation`` rows with
      ``cutoffs``);
    - ``truncation_impedance``: one (n,) complex128 impedance (N·s/m) per row of
      ``summary["truncation"]``, in its order (empty without ``cutoffs``).
    """

    freq_hz: np.ndarray
    impedance: Dict[str, np.ndarray]
    summary: Dict[str, Any]
    truncation_impedance: List[np.ndarray]


def _check(cutoffs, residual_vectors, target_error) -> List[int]:
    """The option checks of ``modalflex compare`` (the same rules and messages, naming the
    keyword)."""
    from . import InputError

    if cutoffs is not None:
        bad = [x for x in cutoffs if not (math.isfinite(x) and x > 0.0)]
        if bad:
            raise InputError(f"cutoffs: every cutoff must be a positive frequency in Hz, got {bad[0]}")
        if len(set(cutoffs)) < 2:
            raise InputError("cutoffs needs at least two different cutoffs (each is compared "
                             "with the highest)")
    elif residual_vectors is not None or target_error is not None:
        raise InputError("residual_vectors and target_error are only used with cutoffs")
    orders: List[int] = []
    for o in residual_vectors or ():
        if o not in (0, 1, 2):
            raise InputError(f"residual_vectors: order {o} is not one of 0 (plain "
                             "Craig-Bampton), 1, 2")
        if int(o) in orders:
            raise InputError(f"residual_vectors: order {o} given twice")
        orders.append(int(o))
    if target_error is not None and not (math.isfinite(target_error) and target_error > 0.0):
        raise InputError("target_error must be a positive relative deviation (e.g. 0.01 for "
                         f"1 %), got {target_error}")
    return orders


def compare(params: Union[None, PathLike, Mapping[str, float]] = None,
            data: Optional[PathLike] = None, cutoffs: Optional[Sequence[float]] = None, *,
            rig: str = "middle", variants: Sequence[str] = ("rigid", "flexible"),
            residual_vectors: Optional[Sequence[int]] = None,
            target_error: Optional[float] = None, cache: Optional[PathLike] = None,
            progress: Optional[Callable[[str], None]] = None) -> Comparison:
    """The rigid and the flexible hand model on a single-finger impedance rig, as
    ``modalflex compare`` runs them (without its plots and files).

    - ``params``: a hand parameter file (TOML), or a dict key → value (SI units, the keys
      of :func:`params`) applied on top of the shipped defaults; default the defaults.
    - ``data``: a measured impedance CSV (``freq_hz,mag,phase_deg`` or ``freq_hz,re,im``,
      N·s/m): adds the error metrics per variant to the summary (``errors``).
    - ``cutoffs``: the truncation study of the flexible variant at these cutoffs (Hz, at
      least two), each compared with the highest, at the ``residual_vectors`` orders
      (default the parameters' ``reduction.residual_vectors``); ``target_error`` (relative)
      adds the cheapest (cutoff, order) meeting it as ``summary["recommended"]``.
    - ``rig``: ``index``, ``middle``, ``ring``, ``little`` or ``thumb`` (the grip rig is the
      CLI's only: ``modalflex compare --rig grip``); ``variants``: which to run.
    - ``cache``: folder of reduced wobbling masses reused when their provenance matches
      (default: a temporary folder, removed afterwards — pass one to reuse reductions).
    - ``progress``: called with one message string per stage.

    The GIL is released while it runs (taken only to call ``progress``). Returns
    :class:`Comparison`."""
    orders = _check(cutoffs, residual_vectors, target_error)
    path, overrides = None, []
    if isinstance(params, Mapping):
        overrides = [(str(k), float(v)) for k, v in params.items()]
    elif params is not None:
        path = os.fspath(params)

    def go(folder: str) -> Comparison:
        try:
            text, runs, rows = _native.hand_compare(
                path, overrides, None if data is None else os.fspath(data),
                None if cutoffs is None else [float(c) for c in cutoffs], orders,
                None if target_error is None else float(target_error), str(rig),
                [str(v) for v in variants], folder, progress)
        except _native.NativeError as e:
            _raise(e)
        f = lambda b: np.frombuffer(b, dtype="<f8").astype(np.float64)  # noqa: E731
        z = lambda b: np.frombuffer(b, dtype="<c16").astype(np.complex128)  # noqa: E731
        freq = f(runs[0][1]) if runs else np.zeros(0)
        return Comparison(freq_hz=freq, impedance={name: z(v) for name, _, v in runs},
                          summary=json.loads(text),
                          truncation_impedance=[z(v) for _, _, v in rows])

    if cache is None:
        with tempfile.TemporaryDirectory() as d:
            return go(d)
    return go(os.fspath(cache))
