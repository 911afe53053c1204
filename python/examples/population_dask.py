"""A small population study in parallel workers: the flexible middle-finger segments of
hands at several percentiles of size, reduced side by side, sharing one cache folder.

Run (from the repository, after ``pip install ./python``)::

    python python/examples/population_dask.py                     # P5, P50, P95; 2 workers
    python python/examples/population_dask.py --percentiles 5,25,50,75,95 --workers 4

Distribution uses what Python users already run, not a scheduler of ours: Dask
(``dask.delayed`` on its process pool) when it is installed, else ``multiprocessing``. A
member is a hand length and breadth at the same percentile of the shipped parameters'
normal distributions (``population.*``, ANSUR II men); as the library's population rule
does, its segment lengths scale with the length ratio and the diameters with the breadth
ratio against the reference hand. Each task meshes one segment of one member and reduces
it with ``reduce(..., cache=FOLDER)``: the body is written there under its reduction key
(atomically, so workers never see half a file), and a second run, or a member that repeats
an earlier one, reads it back instead of reducing. Tasks return the bodies themselves
(bodies pickle as their ``.mfb`` bytes); the main process prints each segment's mass and
first bone-clamped frequency per member.
"""
import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import modalflex as mf

SEGMENTS = ("proximal", "middle", "distal")


def member_geometry(pct: float):
    """(hand length m, breadth m, {segment: (outer diameter, bore, length) in m})."""
    p = {k: v["value"] for k, v in mf.hand.params().items()}
    z = statistics.NormalDist().inv_cdf(pct / 100.0)
    hl = p["population.hand_length_mean"] + z * p["population.hand_length_sd"]
    hb = p["population.hand_breadth_mean"] + z * p["population.hand_breadth_sd"]
    sl, sb = hl / p["population.reference_hand_length"], hb / p["population.reference_hand_breadth"]
    geo = {}
    for seg in SEGMENTS:
        length = p[f"middle.{seg}.length"] + p.get(f"middle.{seg}.tip_length", 0.0)
        geo[seg] = (sb * p[f"middle.{seg}.outer_diameter"], sb * p[f"middle.{seg}.bone_diameter"],
                    sl * length)
    return hl, hb, geo


def reduce_segment(task):
    """One task (runs in a worker): mesh and reduce one segment, through the shared cache."""
    od, bore, length, size, max_freq, cache = task
    p = {k: v["value"] for k, v in mf.hand.params().items()}
    mesh = mf.tube_mesh(od, bore, length, size)
    patch = f"sector:-36.87,36.87,{length / 2 - 0.003},{length / 2 + 0.003}"
    t0 = time.perf_counter()
    body = mf.reduce(mesh, {"bone": "bore", "dummy": "dummy"}, {"dummy": patch},
                     youngs=p["tissue.youngs_modulus"], poisson=p["tissue.poisson_ratio"],
                     density=p["tissue.density"], max_freq=max_freq, keep_shapes=False,
                     cache=cache)
    return body, body.from_cache, time.perf_counter() - t0, os.getpid()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--percentiles", default="5,50,95")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--size", type=float, default=0.004, help="element size (m)")
    ap.add_argument("--max-freq", type=float, default=600.0, help="cutoff (Hz)")
    ap.add_argument("--cache", type=Path, help="shared cache folder (default: a temporary one)")
    a = ap.parse_args()
    pcts = [float(x) for x in a.percentiles.split(",")]
    tmp = None
    if a.cache is None:
        tmp = tempfile.TemporaryDirectory()
        a.cache = Path(tmp.name)
    members = {pct: member_geometry(pct) for pct in pcts}
    tasks = [(*members[pct][2][seg], a.size, a.max_freq, os.fspath(a.cache))
             for pct in pcts for seg in SEGMENTS]
    t0 = time.perf_counter()
    try:
        import dask

        engine = f"dask ({a.workers} processes)"
        with dask.config.set(scheduler="processes", num_workers=a.workers):
            results = dask.compute(*[dask.delayed(reduce_segment)(t) for t in tasks])
    except ImportError:
        import multiprocessing

        engine = f"multiprocessing ({a.workers} processes)"
        with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
            results = pool.map(reduce_segment, tasks)
    wall = time.perf_counter() - t0
    print(f"{len(tasks)} reductions on {engine} in {wall:.1f} s, cache {a.cache}")
    print(f"{'member':<6} {'hand mm':>13} {'segment':<9} {'mass g':>7} {'modes':>5} "
          f"{'f1 Hz':>7} {'cached':>6} {'s':>5} {'pid':>7}")
    it = iter(results)
    for pct in pcts:
        hl, hb, _ = members[pct]
        for seg in SEGMENTS:
            body, hit, dt, pid = next(it)
            f = body.fixed_interface_frequencies_hz
            print(f"P{pct:<5g} {hl * 1e3:>6.1f}x{hb * 1e3:<6.1f} {seg:<9} {body.mass * 1e3:>7.2f} "
                  f"{len(f):>5} {f[0] if len(f) else float('nan'):>7.1f} "
                  f"{'yes' if hit else 'no':>6} {dt:>5.1f} {pid:>7}")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
