"""A modal-truncation study of one flexible body, in a script: how the cutoff and the
residual vectors change the body's dynamic response, and what each costs.

Run (from the repository, after ``pip install ./python``)::

    python python/examples/truncation.py
    python python/examples/truncation.py --cutoffs 300,450,600,900,1500 --size 0.003

The middle phalanx's wobbling mass of the shipped hand parameters (a soft-tissue tube,
``bone`` interface on the bore, ``dummy`` on a 6 mm sector of the outer surface) is reduced
at each cutoff (Hz) with 0, 1 and 2 blocks of residual vectors. Each body's driving-point
receptance at the dummy with the bone held, 10–500 Hz, is compared with the reference (the
highest cutoff with two blocks): the table gives the modes kept, the reduced DOFs, the
reduction time, the largest relative deviation of the receptance over the band and the
share of the bone-clamped effective mass (x) the kept modes carry — a classical truncation
measure, from one complete modal solution. With matplotlib it plots the deviation against
the cutoff (``truncation.png`` or ``--plot FILE``).
"""
import argparse
import time
from pathlib import Path

import numpy as np

import modalflex as mf


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cutoffs", default="450,600,800", help="Hz, comma-separated")
    ap.add_argument("--size", type=float, default=0.0035, help="element size (m)")
    ap.add_argument("--plot", type=Path, default=Path("truncation.png"))
    a = ap.parse_args()
    cutoffs = sorted(float(c) for c in a.cutoffs.split(","))
    p = {k: v["value"] for k, v in mf.hand.params().items()}
    od, bore, length = (p[f"middle.middle.{k}"] for k in ("outer_diameter", "bone_diameter",
                                                          "length"))
    E, nu, rho = (p[f"tissue.{k}"] for k in ("youngs_modulus", "poisson_ratio", "density"))
    mesh = mf.tube_mesh(od, bore, length, a.size)
    itfs = {"bone": "bore", "dummy": "dummy"}
    patch = {"dummy": f"sector:-36.87,36.87,{length / 2 - 0.003},{length / 2 + 0.003}"}
    freqs = np.arange(10.0, 500.0 + 1e-9, 2.0)
    md = mf.modes(mesh, youngs=E, poisson=nu, density=rho, fix=("bore",), max_freq=cutoffs[-1])
    runs = {}
    for fc in cutoffs:
        for order in (0, 1, 2):
            t0 = time.perf_counter()
            b = mf.reduce(mesh, itfs, patch, youngs=E, poisson=nu, density=rho, max_freq=fc,
                          residual_vectors=order, keep_shapes=False)
            dt = time.perf_counter() - t0
            runs[fc, order] = (b, dt, b.frf(fix="bone", drive="dummy:x", freq_hz=freqs))
    ref = runs[cutoffs[-1], 2][2]
    print(f"middle phalanx wobbling mass: {len(mesh.nodes)} nodes, E = {E:g} Pa; reference: "
          f"{cutoffs[-1]:g} Hz with 2 blocks of residual vectors")
    print(f"{'cutoff Hz':>9} {'order':>5} {'modes':>5} {'DOFs':>5} {'reduce s':>8} "
          f"{'max |dH|/|H|':>12} {'eff. mass x %':>13}")
    dev = {}
    for (fc, order), (b, dt, h) in runs.items():
        dev[fc, order] = np.max(np.abs(h - ref) / np.abs(ref))
        kept = md.frequencies_hz < fc
        share = md.effective_mass[kept, 0].sum() / md.moving_mass[0]
        print(f"{fc:>9g} {order:>5} {len(b.fixed_interface_frequencies_hz):>5} "
              f"{b.K.shape[0]:>5} {dt:>8.2f} {dev[fc, order]:>12.3e} {100 * share:>13.1f}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no plot")
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    for order in (0, 1, 2):
        pts = [(fc, dev[fc, order]) for fc in cutoffs if dev[fc, order] > 0]
        if pts:
            ax.semilogy(*zip(*pts), "o-", label=f"{order} residual-vector blocks")
    ax.set(xlabel="cutoff (Hz)", ylabel="max relative deviation of the receptance",
           title="dummy receptance (bone held), 10-500 Hz")
    ax.legend()
    fig.tight_layout()
    fig.savefig(a.plot, dpi=120)
    print(f"wrote {a.plot}")


if __name__ == "__main__":
    main()
