"""modalflex from Python: tetrahedral meshes, complete modal solutions, Craig–Bampton flexible
bodies and multibody model runs, with numpy arrays in and out.

Units are SI everywhere (m, kg, s, N, Pa); frequencies are in Hz. Errors raise
:class:`modalflex.Error` (``InputError`` for bad values or file contents, a ``ValueError``;
``FileError`` for files that cannot be read or written, an ``OSError``) with the message the
command-line tool prints.
"""
from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass
from typing import Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from . import _native
from . import hand  # noqa: E402,F401  (modalflex.hand.params)

__version__ = _native.__version__

__all__ = [
    "Error",
    "InputError",
    "FileError",
    "Mesh",
    "Modes",
    "ReducedBody",
    "tube_mesh",
    "read_mesh",
    "modes",
    "reduce",
    "load_body",
    "run",
]


class Error(Exception):
    """Base class of every modalflex error."""


class InputError(Error, ValueError):
    """A bad value, option or file content (the message names it)."""


class FileError(Error, OSError):
    """A file that cannot be read or written."""


def _translated(f):
    """Re-raises the native error as the package's exception class."""

    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        try:
            return f(*args, **kwargs)
        except _native.NativeError as e:
            kind, message = e.args[0] if len(e.args) == 1 else e.args
            cls = FileError if kind == "file" else InputError
            raise cls(message) from None

    return wrapper


class Mesh:
    """A Tet4 or Tet10 mesh: ``nodes`` (n, 3) float64 in m, ``elements`` (m, 4 or 10) int64
    zero-based, ``node_sets`` name → int64 index array."""

    def __init__(self, native: "_native.NativeMesh"):
        self._native = native
        self.nodes = np.asarray(native.nodes_flat(), dtype=np.float64).reshape(-1, 3)
        npe = native.nodes_per_element()
        self.elements = np.asarray(native.elements_flat(), dtype=np.int64).reshape(-1, npe)
        self.node_sets: Dict[str, np.ndarray] = {
            k: np.asarray(v, dtype=np.int64) for k, v in native.node_sets().items()
        }

    @property
    def order(self) -> int:
        """1 (Tet4) or 2 (Tet10)."""
        return 2 if self.elements.shape[1] == 10 else 1

    @_translated
    def write(self, path: os.PathLike | str) -> None:
        """Writes the mesh as Gmsh MSH 4.1 (atomically)."""
        self._native.write(os.fspath(path))

    def __reduce__(self):
        return (_mesh_from_bytes, (bytes(self._native.to_bytes()),))

    def __repr__(self) -> str:
        return f"Mesh({len(self.nodes)} nodes, {len(self.elements)} Tet{4 if self.order == 1 else 10} elements, sets {sorted(self.node_sets)})"


@_translated
def _mesh_from_bytes(b: bytes) -> Mesh:
    return Mesh(_native.mesh_from_bytes(b))


@_translated
def tube_mesh(outer_diameter: float, inner_diameter: float, length: float, size: float,
              order: int = 2) -> Mesh:
    """A tube along z (0 … ``length``, m) with diameters in m and target element size ``size``
    (m); ``order`` 1 = Tet4, 2 = Tet10. Sets: ``bore``, ``outer``, ``ends``, ``volume``."""
    return Mesh(_native.tube_mesh(float(outer_diameter), float(inner_diameter), float(length),
                                  float(size), int(order)))


@_translated
def read_mesh(path: os.PathLike | str) -> Mesh:
    """Reads a Gmsh MSH file (4.1 or 2.2 ASCII, Tet4 or Tet10, physical groups as sets)."""
    return Mesh(_native.read_mesh(os.fspath(path)))


@dataclass(frozen=True)
class Modes:
    """Every mode below the cutoff: ``frequencies_hz`` (ascending), ``sturm_count`` (the
    inertia count below the cutoff, equal to the number found) and ``free_dofs``."""

    frequencies_hz: np.ndarray
    sturm_count: Optional[int]
    free_dofs: int


@_translated
def modes(mesh: Mesh, youngs: float = 1e6, poisson: float = 0.45, density: float = 1050.0,
          fix: Sequence[str] = ("bore",), max_freq: float = 1500.0) -> Modes:
    """All modes below ``max_freq`` (Hz) of the linear-elastic mesh (E in Pa, ρ in kg/m³) with
    the nodes of the ``fix`` sets clamped (``fix=()``: free-free), proved complete by an
    inertia count. The GIL is released while it runs."""
    f, sturm, n = _native.modes(mesh._native, float(youngs), float(poisson), float(density),
                                list(fix), float(max_freq))
    return Modes(np.asarray(f, dtype=np.float64), sturm, n)


class ReducedBody:
    """A reduced flexible body: ``mass`` (kg), ``com`` (3,) m, ``inertia`` (3, 3) kg·m² about
    the centre of mass, ``fixed_interface_frequencies_hz``, ``orthonormal_frequencies_hz``,
    the reduced ``K`` (N/m …) and ``M`` (kg …) as (n, n) arrays and the ``interfaces``."""

    def __init__(self, native: "_native.NativeBody"):
        self._native = native
        self.mass = native.mass()
        self.com = np.asarray(native.com(), dtype=np.float64)
        self.inertia = np.asarray(native.inertia(), dtype=np.float64)
        self.fixed_interface_frequencies_hz = np.asarray(
            native.fixed_interface_frequencies_hz(), dtype=np.float64)
        self.orthonormal_frequencies_hz = np.asarray(native.orthonormal_frequencies_hz(),
                                                     dtype=np.float64)
        self.interfaces = list(native.interfaces())

    @property
    def K(self) -> np.ndarray:
        n = self._native.n_coordinates()
        return np.asarray(self._native.stiffness_flat(), dtype=np.float64).reshape(n, n, order="F")

    @property
    def M(self) -> np.ndarray:
        n = self._native.n_coordinates()
        return np.asarray(self._native.mass_flat(), dtype=np.float64).reshape(n, n, order="F")

    @_translated
    def save(self, path: os.PathLike | str) -> None:
        """Writes the body as a ``.mfb`` file (atomically; ``modalflex inspect`` reads it)."""
        self._native.save(os.fspath(path))

    def __reduce__(self):
        return (_body_from_bytes, (bytes(self._native.to_bytes()),))

    def __repr__(self) -> str:
        return (f"ReducedBody({self._native.n_coordinates()} coordinates, mass {self.mass:.6g} kg, "
                f"interfaces {self.interfaces})")


@_translated
def _body_from_bytes(b: bytes) -> ReducedBody:
    return ReducedBody(_native.body_from_bytes(b))


@_translated
def load_body(path: os.PathLike | str) -> ReducedBody:
    """Reads a ``.mfb`` body (every array checked against its SHA-256)."""
    return ReducedBody(_native.load_body(os.fspath(path)))


@_translated
def reduce(mesh: Mesh, interfaces: Mapping[str, str], patches: Optional[Mapping[str, str]] = None,
           youngs: float = 1e6, poisson: float = 0.45, density: float = 1050.0,
           max_freq: float = 1500.0, residual_vectors: int = 1,
           damping: float = 0.05, keep_shapes: bool = True) -> ReducedBody:
    """Craig–Bampton reduction: ``interfaces`` maps interface names to node sets (rigid RBE2
    spiders), ``patches`` defines extra node sets by selector (``"box:X0,X1,Y0,Y1,Z0,Z1"`` in
    m or ``"sector:TH0,TH1,Z0,Z1"``, degrees and m, on ``outer``); every fixed-interface mode
    below ``max_freq`` (Hz) plus ``residual_vectors`` blocks of residual vectors; ``damping``
    is the constant modal damping ratio of every elastic mode; ``keep_shapes=False`` leaves the mode shapes at every
    node out (much smaller files). The same defaults as ``modalflex reduce``. The GIL is
    released while it runs."""
    return ReducedBody(_native.reduce(mesh._native, list(interfaces.items()), dict(patches or {}),
                                      float(youngs), float(poisson), float(density),
                                      float(max_freq), int(residual_vectors), float(damping),
                                      bool(keep_shapes)))


@_translated
def run(model: os.PathLike | str, output: Optional[os.PathLike | str] = None) -> dict:
    """Runs a multibody model file (TOML) into the folder ``output`` (default: a temporary
    folder, removed afterwards); returns its summary (the ``summary.json`` it writes) as a
    dict."""
    if output is None:
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            return json.loads(_native.run(os.fspath(model), d))
    return json.loads(_native.run(os.fspath(model), os.fspath(output)))
