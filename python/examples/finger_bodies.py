"""Three flexible finger bodies from meshes, in a script: the proximal, middle and distal
wobbling masses of a finger as soft-tissue tubes around the bone, with the sizes and the
tissue of the shipped hand parameters.

Run (from the repository, after ``pip install ./python``)::

    python python/examples/finger_bodies.py                       # middle finger, 3 mm mesh
    python python/examples/finger_bodies.py --finger index --size 0.0025 --out bodies/

Each segment is meshed (Tet10), gets a ``bone`` interface on its bore and a ``dummy``
interface on a 73.74° sector of its outer surface, 6 mm long, centred, facing +x (rigid
spiders), and is reduced by Craig–Bampton with every fixed-interface mode below
``--max-freq`` (Hz). The bone-clamped modes of each mesh come with their effective masses.
It prints a table (modes, reduced DOFs, mass, first frequencies) and, when matplotlib is
installed, plots the bone-clamped modes (cumulative effective mass against frequency) and
the dummy's driving-point receptance with the bone held to ``finger_bodies.png`` (or
``--plot FILE``). With ``--out DIR`` it writes the bodies as ``.mfb`` files (``modalflex
inspect``, ``frf`` and ``run`` read them).
"""
import argparse
import time
from pathlib import Path

import numpy as np

import modalflex as mf


def segments(finger: str):
    """(name, outer diameter m, bore m, length m) of the three segments, from the hand
    parameters (the distal tube is longer by the tip's soft tissue)."""
    p = {k: v["value"] for k, v in mf.hand.params().items()}
    out = []
    for seg in ("proximal", "middle", "distal"):
        length = p[f"{finger}.{seg}.length"] + p.get(f"{finger}.{seg}.tip_length", 0.0)
        out.append((seg, p[f"{finger}.{seg}.outer_diameter"],
                    p[f"{finger}.{seg}.bone_diameter"], length))
    tissue = (p["tissue.youngs_modulus"], p["tissue.poisson_ratio"], p["tissue.density"])
    return out, tissue


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--finger", default="middle", help="index, middle, ring or little")
    ap.add_argument("--size", type=float, default=0.003, help="element size (m)")
    ap.add_argument("--max-freq", type=float, default=600.0, help="cutoff (Hz)")
    ap.add_argument("--out", type=Path, help="folder for the .mfb files")
    ap.add_argument("--plot", type=Path, default=Path("finger_bodies.png"))
    a = ap.parse_args()
    segs, (E, nu, rho) = segments(a.finger)
    freqs = np.arange(10.0, 500.0 + 1e-9, 2.0)
    rows = []
    print(f"{a.finger} finger, E = {E:g} Pa, nu = {nu}, rho = {rho:g} kg/m^3, "
          f"cutoff {a.max_freq:g} Hz, element size {a.size * 1e3:g} mm")
    print(f"{'segment':<9} {'nodes':>6} {'modes':>5} {'DOFs':>5} {'mass g':>7} "
          f"{'f1 clamped Hz':>13} {'eff. mass x %':>13} {'s':>5}")
    for name, od, bore, length in segs:
        t0 = time.perf_counter()
        mesh = mf.tube_mesh(od, bore, length, a.size, order=2)
        # A 73.74° sector of the outer surface facing +x, 6 mm long, centred (m, degrees).
        patch = f"sector:-36.87,36.87,{length / 2 - 0.003},{length / 2 + 0.003}"
        body = mf.reduce(mesh, {"bone": "bore", "dummy": "dummy"}, {"dummy": patch},
                         youngs=E, poisson=nu, density=rho, max_freq=a.max_freq,
                         keep_shapes=False)
        md = mf.modes(mesh, youngs=E, poisson=nu, density=rho, fix=("bore",),
                      max_freq=a.max_freq)
        h = body.frf(fix="bone", drive="dummy:x", freq_hz=freqs)
        dt = time.perf_counter() - t0
        rows.append((name, md, h))
        f1 = md.frequencies_hz[0] if len(md.frequencies_hz) else float("nan")
        print(f"{name:<9} {len(mesh.nodes):>6} {len(body.fixed_interface_frequencies_hz):>5} "
              f"{body.K.shape[0]:>5} {body.mass * 1e3:>7.2f} {f1:>13.1f} "
              f"{100 * md.captured_mass_fraction[0]:>13.1f} {dt:>5.1f}")
        if a.out:
            a.out.mkdir(parents=True, exist_ok=True)
            body.save(a.out / f"{a.finger}-{name}.mfb")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no plot")
        return
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for i, (name, md, h) in enumerate(rows):
        f = md.frequencies_hz
        for c, ls in zip(range(3), ("-", "--", ":")):
            share = np.cumsum(md.effective_mass[:, c]) / md.moving_mass[c]
            ax1.step(f, 100 * share, where="post", ls=ls, color=f"C{i}",
                     label=f"{name} {'xyz'[c]}")
        ax2.loglog(freqs, np.abs(h), color=f"C{i}", label=name)
    ax1.set(xlabel="frequency of the bone-clamped mode (Hz)",
            ylabel="cumulative effective mass (% of the moving mass)",
            title="bone-clamped modes")
    ax2.set(xlabel="frequency (Hz)", ylabel="|receptance| dummy x (m/N)",
            title="dummy driving point, bone held")
    ax1.legend(fontsize=7, ncol=3)
    ax2.legend()
    fig.tight_layout()
    fig.savefig(a.plot, dpi=120)
    print(f"wrote {a.plot}")


if __name__ == "__main__":
    main()
