"""Type stubs of the native module ``modalflex._native`` (PyO3). Use the package
``modalflex`` instead: it turns these plain values into numpy arrays and raises the package's
exceptions. Units: SI (m, kg, s, N, Pa), frequencies in Hz. Byte strings carry little-endian
float64 (``"<f8"``) or complex128 (``"<c16"``) arrays; int64 inputs as ``"<i8"``."""
from typing import Callable, Dict, List, Optional, Sequence, Tuple

__version__: str

Progress = Optional[Callable[[str], None]]
Triplets = Tuple[bytes, bytes, bytes]

class NativeError(Exception):
    """``NativeError(kind, message)``: kind ``"input"`` or ``"file"``."""

class NativeMesh:
    def nodes_flat(self) -> List[float]:
        """Node coordinates (m), flat x0, y0, z0, x1, …"""
    def elements_flat(self) -> List[int]:
        """Connectivity, zero-based, ``nodes_per_element`` indices per element."""
    def nodes_per_element(self) -> int:
        """4 (Tet4) or 10 (Tet10)."""
    def node_sets(self) -> Dict[str, List[int]]:
        """Set name → sorted zero-based node indices."""
    def write(self, path: str) -> None:
        """Writes Gmsh MSH 4.1 (atomically)."""
    def to_bytes(self) -> bytes:
        """The MSH 4.1 bytes (pickling)."""

class NativeBody:
    def mass(self) -> float:
        """kg."""
    def com(self) -> Tuple[float, float, float]:
        """Centre of mass, m."""
    def inertia(self) -> List[List[float]]:
        """3 × 3 about the centre of mass, kg·m²."""
    def fixed_interface_frequencies_hz(self) -> List[float]: ...
    def orthonormal_frequencies_hz(self) -> List[float]: ...
    def n_coordinates(self) -> int: ...
    def stiffness_flat(self) -> List[float]:
        """Reduced K, column-major n × n."""
    def mass_flat(self) -> List[float]:
        """Reduced M, column-major n × n."""
    def interfaces(self) -> List[str]: ...
    def material(self) -> Optional[Tuple[float, float, float]]:
        """(E in Pa, ν, ρ in kg/m³), or None for a body from matrices."""
    def effective_cutoff_hz(self) -> float: ...
    def with_material(self, youngs: float, density: float) -> "NativeBody":
        """E in Pa, ρ in kg/m³."""
    def frf(self, fix: List[str], dofs: List[str], freqs: List[float],
            loss_factor: Optional[float] = None) -> bytes:
        """Complex128 bytes, row-major (frequencies × dofs): each DOF's receptance to a unit
        load at ``dofs[0]`` (m/N, rad/(N·m), or across)."""
    def save(self, path: str) -> None: ...
    def to_bytes(self) -> bytes:
        """The ``.mfb`` bytes (pickling)."""

def tube_mesh(outer_diameter: float, inner_diameter: float, length: float, size: float,
              order: int) -> NativeMesh:
    """Lengths in m."""
def read_mesh(path: str) -> NativeMesh: ...
def mesh_from_bytes(bytes: bytes) -> NativeMesh: ...
def modes(mesh: NativeMesh, youngs: float, poisson: float, density: float, fix: List[str],
          max_freq: float, shapes: bool = False,
          about: Optional[Tuple[float, float, float]] = None,
          progress: Progress = None) -> dict:
    """Keys: frequencies_hz (f8 bytes), sturm_count, free_dofs, dofs (flat node, component
    pairs), shapes (f8 bytes column-major free_dofs × modes, or None), participation and
    effective_mass (f8 bytes row-major modes × 6: x, y, z, rx, ry, rz), moving_mass (6
    values, kg and kg·m²), about (m)."""
def reduce(mesh: NativeMesh, interfaces: List[Tuple[str, str]], patches: Dict[str, str],
           youngs: float, poisson: float, density: float, max_freq: float,
           residual_vectors: int, damping_ratio: float, keep_shapes: bool,
           progress: Progress = None, cache: Optional[str] = None) -> Tuple[NativeBody, bool]:
    """The body and whether it came from ``cache`` (a folder of ``<key>.mfb`` files)."""
def reduce_matrices_native(k: Triplets, m: Triplets, nodes: bytes, sets: Dict[str, List[int]],
                           interfaces: List[Tuple[str, str]], patches: List[Tuple[str, str]],
                           max_freq: float, residual_vectors: int, damping_ratio: float,
                           keep_shapes: bool, progress: Progress = None) -> NativeBody:
    """K (N/m) and M (kg) as (rows i8, cols i8, vals f8) bytes over all 3·n DOFs; nodes as
    f8 bytes (n × 3, m)."""
def load_body(path: str) -> NativeBody: ...
def body_from_bytes(bytes: bytes) -> NativeBody: ...
def hand_params(path: Optional[str] = None) -> List[Tuple[str, float, str, str]]:
    """(key, value, unit, description) rows."""
def hand_compare(params: Optional[str], overrides: Sequence[Tuple[str, float]],
                 data: Optional[str], cutoffs: Optional[List[float]], orders: List[int],
                 target_error: Optional[float], rig: str, variants: List[str], cache: str,
                 progress: Progress = None
                 ) -> Tuple[str, List[Tuple[str, bytes, bytes]], List[Tuple[str, bytes, bytes]]]:
    """(summary JSON, per variant (name, freq f8 bytes Hz, impedance c16 bytes N·s/m), per
    truncation row (label, freq, impedance))."""
def run(model: str, output: str) -> str:
    """The summary JSON."""
def run_dict(json: str, base_dir: str, output: str) -> str:
    """The summary JSON."""
