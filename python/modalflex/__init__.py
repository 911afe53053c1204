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
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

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
    "RunResults",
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


def _f64(b: bytes) -> np.ndarray:
    """float64 values from the native module's little-endian bytes (a writable copy)."""
    return np.frombuffer(b, dtype="<f8").astype(np.float64)


def _c128(b: bytes) -> np.ndarray:
    """complex128 values from the native module's little-endian (re, im) pairs."""
    return np.frombuffer(b, dtype="<c16").astype(np.complex128)


@dataclass(frozen=True)
class Modes:
    """Every mode below the cutoff, with the effective masses of the rigid base motions.

    - ``frequencies_hz``: (n_modes,) float64, Hz, ascending.
    - ``sturm_count``: the inertia count of eigenvalues below the cutoff (equal to
      ``n_modes`` when the solution is complete), ``None`` when not proved.
    - ``free_dofs``: the number of free DOFs (the size of K and M).
    - ``dofs``: (free_dofs, 2) int64, the (node, component) of each free DOF, component
      0 = x, 1 = y, 2 = z. The order is node-major, x, y, z, with the DOFs of the ``fix``
      sets removed (the rows of ``shapes``; the ``dofs.csv`` of ``modes --export-matrices``).
    - ``shapes``: (free_dofs, n_modes) float64 M-orthonormal mode shapes (φᵀMφ = 1 with M in
      kg, so the entries are in 1/√kg), rows in ``dofs`` order; ``None`` unless asked for
      (``shapes=True``).
    - ``effective_mass``: (n_modes, 3) float64, kg — the effective modal mass of each mode
      for a rigid base translation along x, y, z (Γ², Γ = φᵀ M r with r the unit translation
      at the free DOFs; the base is the ``fix`` sets, or a rigid motion of the free body).
    - ``effective_inertia``: (n_modes, 3) float64, kg·m² — the same for base rotations about
      the x, y, z axes through ``rotation_point``.
    - ``participation_factors``: (n_modes, 6) float64 — Γ for x, y, z (√kg) and rx, ry, rz
      (√kg·m); signs follow the (arbitrary) signs of the shapes.
    - ``moving_mass``: (3,) kg and ``moving_inertia``: (3,) kg·m² — what the effective
      masses (inertias) of all modes sum to: the mass that moves with the base.
    - ``rotation_point``: (3,) m.
    """

    frequencies_hz: np.ndarray
    sturm_count: Optional[int]
    free_dofs: int
    dofs: np.ndarray
    shapes: Optional[np.ndarray]
    effective_mass: np.ndarray
    effective_inertia: np.ndarray
    participation_factors: np.ndarray
    moving_mass: np.ndarray
    moving_inertia: np.ndarray
    rotation_point: np.ndarray

    @property
    def captured_mass_fraction(self) -> np.ndarray:
        """(3,) Σ effective_mass / moving_mass per direction x, y, z: the share of the base's
        moving mass these modes carry (dimensionless)."""
        return self.effective_mass.sum(axis=0) / np.maximum(self.moving_mass, np.finfo(float).tiny)


@_translated
def modes(mesh: Mesh, youngs: float = 1e6, poisson: float = 0.45, density: float = 1050.0,
          fix: Sequence[str] = ("bore",), max_freq: float = 1500.0, shapes: bool = False,
          about: Optional[Sequence[float]] = None,
          progress: Optional[Callable[[str], None]] = None) -> Modes:
    """All modes below ``max_freq`` (Hz) of the linear-elastic mesh (``youngs`` E in Pa,
    ``poisson`` ν, ``density`` ρ in kg/m³) with the nodes of the ``fix`` sets clamped
    (``fix=()``: free-free), proved complete by an inertia count; the same solution as
    ``modalflex modes``. ``shapes=True`` keeps the mode shapes ((free_dofs, n_modes) float64).
    The effective masses are for rigid base motions of the fixed sets, rotations about
    ``about`` (m; default the mean of the fixed nodes, of all nodes when none is fixed).
    ``progress`` is called with one message string per solver stage. The GIL is released
    while it runs (taken only to call ``progress``). See :class:`Modes`."""
    d = _native.modes(mesh._native, float(youngs), float(poisson), float(density), list(fix),
                      float(max_freq), bool(shapes),
                      None if about is None else tuple(float(x) for x in about), progress)
    f = _f64(d["frequencies_hz"])
    n = d["free_dofs"]
    shp = None if d["shapes"] is None else _f64(d["shapes"]).reshape(n, len(f), order="F")
    eff = _f64(d["effective_mass"]).reshape(len(f), 6)
    part = _f64(d["participation"]).reshape(len(f), 6)
    moving = np.asarray(d["moving_mass"], dtype=np.float64)
    return Modes(frequencies_hz=f, sturm_count=d["sturm_count"], free_dofs=n,
                 dofs=np.asarray(d["dofs"], dtype=np.int64).reshape(n, 2), shapes=shp,
                 effective_mass=eff[:, :3].copy(), effective_inertia=eff[:, 3:].copy(),
                 participation_factors=part, moving_mass=moving[:3].copy(),
                 moving_inertia=moving[3:].copy(),
                 rotation_point=np.asarray(d["about"], dtype=np.float64))


class ReducedBody:
    """A reduced flexible body (Craig–Bampton, optionally with residual vectors).

    - ``mass`` (kg), ``com`` (3,) m, ``inertia`` (3, 3) kg·m² about the centre of mass, mesh
      axes;
    - ``fixed_interface_frequencies_hz`` (n_modes,) Hz: the kept fixed-interface modes;
    - ``orthonormal_frequencies_hz`` (n,) Hz: the eigenfrequencies of the free reduced body
      (rigid modes at ~0);
    - ``K`` and ``M``: the reduced (n, n) float64 matrices; the first 6 · len(interfaces)
      coordinates are the interface DOFs (x, y, z in m, rx, ry, rz in rad per interface, in
      ``interfaces`` order: K in N/m, N/rad, N·m/rad, M in kg, kg·m, kg·m²), then the modal
      coordinates (mass-normalised: M = 1, K = ω² in 1/s²);
    - ``interfaces``: the interface names; ``material``: (E in Pa, ν, ρ in kg/m³) or ``None``
      for a body reduced from matrices; ``effective_cutoff_hz``: the frequency (Hz) below
      which the kept modes are complete; ``from_cache``: whether :func:`reduce` read it from
      its ``cache`` folder.
    """

    def __init__(self, native: "_native.NativeBody"):
        self._native = native
        self.mass: float = native.mass()
        self.com = np.asarray(native.com(), dtype=np.float64)
        self.inertia = np.asarray(native.inertia(), dtype=np.float64)
        self.fixed_interface_frequencies_hz = np.asarray(
            native.fixed_interface_frequencies_hz(), dtype=np.float64)
        self.orthonormal_frequencies_hz = np.asarray(native.orthonormal_frequencies_hz(),
                                                     dtype=np.float64)
        self.interfaces: List[str] = list(native.interfaces())
        self.material: Optional[Tuple[float, float, float]] = native.material()
        self.effective_cutoff_hz: float = native.effective_cutoff_hz()
        #: True when :func:`reduce` read the body from its ``cache`` folder.
        self.from_cache: bool = False

    @property
    def K(self) -> np.ndarray:
        """The reduced stiffness, (n, n) float64 (units: see the class)."""
        n = self._native.n_coordinates()
        return np.asarray(self._native.stiffness_flat(), dtype=np.float64).reshape(n, n, order="F")

    @property
    def M(self) -> np.ndarray:
        """The reduced mass, (n, n) float64 (units: see the class)."""
        n = self._native.n_coordinates()
        return np.asarray(self._native.mass_flat(), dtype=np.float64).reshape(n, n, order="F")

    @_translated
    def with_material(self, E: float, rho: float) -> "ReducedBody":
        """The same body for Young's modulus ``E`` (Pa) and density ``rho`` (kg/m³), the same
        Poisson's ratio, without a new reduction: the reduced K scales with E, M with ρ, every
        frequency with √(E/ρ) (exact for a homogeneous body); ``effective_cutoff_hz`` scales
        the same way. Fails for a body without a material (reduced from matrices)."""
        return ReducedBody(self._native.with_material(float(E), float(rho)))

    @_translated
    def frf(self, fix: Union[str, Sequence[str]] = (), drive: str = "dummy:x",
            response: Union[None, str, Sequence[str]] = None,
            freq_hz: Union[Sequence[float], np.ndarray] = (),
            loss_factor: Optional[float] = None) -> np.ndarray:
        """Receptances of the reduced body, as ``modalflex frf`` computes them.

        A unit harmonic load at ``drive`` (``"NAME:DIR"``: interface NAME, DIR one of
        ``x y z`` for a force in N, ``rx ry rz`` for a moment in N·m) with the interfaces in
        ``fix`` held (their 6 DOFs zero; a name or a list) and the others free, at the
        frequencies ``freq_hz`` (Hz, ≥ 0). Returns complex128 receptances: the response at
        ``drive`` itself, shape (n_freq,), when ``response`` is ``None``; at ``response``,
        shape (n_freq,), for one ``"NAME:DIR"``; at each of a list, shape (n_freq, n_resp).
        Units: m/N (force → displacement), rad/(N·m) (moment → rotation), rad/N or m/(N·m)
        across. ``loss_factor`` η replaces the body's damping by structural damping
        K → K(1 + iη); the default keeps the body's damping."""
        fix = [fix] if isinstance(fix, str) else list(fix)
        single = response is None or isinstance(response, str)
        resp = [] if response is None else [response] if isinstance(response, str) else list(response)
        f = np.ascontiguousarray(freq_hz, dtype=np.float64).ravel()
        raw = self._native.frf(fix, [drive, *resp], f.tolist(),
                               None if loss_factor is None else float(loss_factor))
        h = _c128(raw).reshape(len(f), 1 + len(resp))
        if response is None:
            return h[:, 0].copy()
        return h[:, 1].copy() if single else h[:, 1:].copy()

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


def _triplets(name: str, a: Any, n: int) -> Tuple[bytes, bytes, bytes]:
    """K or M as (rows, cols, vals) little-endian bytes: from a scipy.sparse matrix or array
    (any format), a dense (n, n) numpy array, or a (rows, cols, vals) tuple of 1-D arrays."""
    if isinstance(a, tuple) and len(a) == 3:
        r, c, v = (np.asarray(x).ravel() for x in a)
    elif hasattr(a, "tocoo"):
        coo = a.tocoo()
        r, c, v = coo.row, coo.col, coo.data
    else:
        d = np.asarray(a, dtype=np.float64)
        if d.shape != (n, n):
            raise InputError(f"matrices: {name} must be {n}x{n} (3 DOFs per node), "
                             f"got shape {d.shape}")
        r, c = np.nonzero(d)
        v = d[r, c]
    if hasattr(a, "shape") and tuple(a.shape) != (n, n):
        raise InputError(f"matrices: {name} must be {n}x{n} (3 DOFs per node), "
                         f"got shape {tuple(a.shape)}")
    if not (np.issubdtype(np.asarray(r).dtype, np.integer)
            and np.issubdtype(np.asarray(c).dtype, np.integer)):
        raise InputError(f"matrices: the row and column indices of {name} must be integers")
    return (np.ascontiguousarray(r, dtype="<i8").tobytes(),
            np.ascontiguousarray(c, dtype="<i8").tobytes(),
            np.ascontiguousarray(v, dtype="<f8").tobytes())


@_translated
def reduce(mesh: Optional[Mesh] = None, interfaces: Optional[Mapping[str, str]] = None,
           patches: Optional[Mapping[str, str]] = None, youngs: float = 1e6,
           poisson: float = 0.45, density: float = 1050.0, max_freq: float = 1500.0,
           residual_vectors: int = 1, damping: float = 0.05, keep_shapes: bool = True, *,
           matrices: Optional[Tuple[Any, Any, Any, Mapping[str, Any]]] = None,
           progress: Optional[Callable[[str], None]] = None,
           cache: Optional[os.PathLike | str] = None) -> ReducedBody:
    """Craig–Bampton reduction of a mesh, or of assembled matrices.

    ``interfaces`` maps interface names to node sets (rigid RBE2 spiders at the set's
    centroid); ``patches`` defines extra node sets by selector (``"box:X0,X1,Y0,Y1,Z0,Z1"``
    in m, or ``"sector:TH0,TH1,Z0,Z1"``, degrees and m, on the set ``outer``). Every
    fixed-interface mode below ``max_freq`` (Hz) is kept, plus ``residual_vectors`` blocks
    of residual vectors (0 = plain Craig–Bampton, 1, 2); ``damping`` is the constant modal
    damping ratio of every elastic mode; ``keep_shapes=False`` leaves the mode shapes at
    every node out (much smaller files). The same defaults as ``modalflex reduce``.

    Either ``mesh`` (a :class:`Mesh`, with ``youngs`` E in Pa, ``poisson`` ν and ``density``
    ρ in kg/m³), or ``matrices=(K, M, nodes, sets)``: the free-free stiffness K (N/m) and
    mass M (kg) over all 3·n DOFs, node-major x, y, z — scipy.sparse matrices or arrays, dense
    (3n, 3n) numpy arrays or (rows, cols, vals) triplets (duplicates summed), symmetric —,
    ``nodes`` (n, 3) in m and ``sets`` name → node indices (a set ``outer`` enables
    ``sector:``). Such a body has no material (``with_material`` refuses it).

    ``cache`` (a folder; mesh input only): the body is read from ``cache/<key>.mfb`` when a
    reduction with the same provenance key (mesh, material, interfaces, cutoff, options; not
    the damping, applied either way) is there, else reduced and written there atomically —
    parallel workers may share one folder. ``body.from_cache`` says which happened.

    ``progress`` is called with one message string per solver stage. The GIL is released
    while it runs (taken only to call ``progress``)."""
    if interfaces is None:
        raise InputError("reduce needs interfaces={name: node set, ...}")
    itfs = list(interfaces.items())
    if (mesh is None) == (matrices is None):
        raise InputError("reduce takes a mesh or matrices=(K, M, nodes, sets), not both "
                         "or neither")
    if matrices is not None:
        if cache is not None:
            raise InputError("cache is for mesh input (matrices have no file provenance)")
        try:
            K, M, nodes, sets = matrices
        except (TypeError, ValueError):
            raise InputError("matrices must be a tuple (K, M, nodes, sets)") from None
        xyz = np.asarray(nodes, dtype=np.float64)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise InputError(f"matrices: nodes must be an (n, 3) array in m, got shape {xyz.shape}")
        n = 3 * len(xyz)
        set_lists = {str(k): [int(i) for i in np.asarray(v).ravel()] for k, v in sets.items()}
        return ReducedBody(_native.reduce_matrices_native(
            _triplets("K", K, n), _triplets("M", M, n),
            np.ascontiguousarray(xyz, dtype="<f8").tobytes(), set_lists, itfs,
            list(dict(patches or {}).items()), float(max_freq), int(residual_vectors),
            float(damping), bool(keep_shapes), progress))
    native, hit = _native.reduce(mesh._native, itfs, dict(patches or {}), float(youngs),
                                 float(poisson), float(density), float(max_freq),
                                 int(residual_vectors), float(damping), bool(keep_shapes),
                                 progress, None if cache is None else os.fspath(cache))
    body = ReducedBody(native)
    body.from_cache = hit
    return body


@dataclass
class RunResults:
    """What a model run produced.

    - ``summary``: the run's ``summary.json`` as a dict (also reachable as ``results[key]``);
    - ``frf_freq_hz`` (n,) Hz and ``frf`` (n,) complex128 — the requested frequency response
      (the quantity and its SI unit are in ``summary["frf"]``); ``None`` without ``[frf]``;
    - ``transient``: column name → (n_steps,) float64 (``t_s`` in s, then the model's
      outputs in SI units); ``None`` without ``[transient]``.
    """

    summary: Dict[str, Any]
    frf_freq_hz: Optional[np.ndarray] = None
    frf: Optional[np.ndarray] = None
    transient: Optional[Dict[str, np.ndarray]] = None

    def __getitem__(self, key: str) -> Any:
        return self.summary[key]


def _read_csv(path: str) -> Dict[str, np.ndarray]:
    """A CSV the run wrote (one header line, numbers) as column name → float64 array."""
    with open(path) as f:
        names = f.readline().strip().split(",")
        rows = [line.split(",") for line in f if line.strip()]
    data = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(names))
    return {n: data[:, i].copy() for i, n in enumerate(names)}


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    raise TypeError(f"model dict: {type(x).__name__} {x!r} is not a TOML value")


@_translated
def run(model: Union[os.PathLike, str, Mapping[str, Any]],
        output: Optional[os.PathLike | str] = None,
        base_dir: Optional[os.PathLike | str] = None) -> RunResults:
    """Runs a multibody model: a model file (TOML) path, or the same model as a dict (the
    TOML's tables as nested dicts, ``[[bodies]]`` as a list of dicts; relative file names
    in it resolve against ``base_dir``, default the current folder, where reductions
    without a ``cache`` key also keep their ``.modalflex-cache``). The files go to the folder
    ``output`` (default: a temporary folder, removed afterwards). Returns
    :class:`RunResults`: the summary dict, the frequency response as complex arrays and
    the transient as a dict of arrays when the model asks for them. The GIL is released
    while it runs."""
    import tempfile

    def go(out: str) -> RunResults:
        if isinstance(model, Mapping):
            try:
                text = json.dumps(model, default=_json_default, allow_nan=False)
            except (TypeError, ValueError) as e:
                raise InputError(str(e)) from None
            base = os.fspath(base_dir) if base_dir is not None else os.getcwd()
            summary = json.loads(_native.run_dict(text, base, out))
        else:
            summary = json.loads(_native.run(os.fspath(model), out))
        res = RunResults(summary)
        if "frf" in summary:
            c = _read_csv(os.path.join(out, "frf.csv"))
            res.frf_freq_hz = c["freq_hz"]
            res.frf = c["re"] + 1j * c["im"]
        if "transient" in summary:
            res.transient = _read_csv(os.path.join(out, "transient.csv"))
        return res

    if output is None:
        with tempfile.TemporaryDirectory() as d:
            return go(d)
    return go(os.fspath(output))
