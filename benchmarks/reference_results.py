"""Write, or compare, the four reference results files that guard refactors.

The files: the prototype under SUMO traffic and under CA traffic (12 s, all outputs), the
moving force and the sprung mass on the 25 m beam.  They are written through the ``cosim`` command
line only, so the same script runs against any commit of the project::

    python benchmarks/reference_results.py write DIR          # with the code of this checkout
    python benchmarks/reference_results.py write DIR --set bridge.static_correction=false
    python benchmarks/reference_results.py compare DIR_A DIR_B

``--set`` overrides (repeatable) are passed to every case after its own.

``compare`` checks every dataset of every file for exact (bit) equality and lists any that differ;
attributes that depend on the wall clock (``created``, ``wall_time_s``, ``realtime_factor``, the per-step
timers) or on the version of the code are skipped.  It exits 1 when anything differs.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from cosim.io.reader import file_datasets, same_values

ROOT = Path(__file__).resolve().parents[1]

CASES: dict[str, tuple[str, list[str]]] = {
    "prototype-sumo": ("scenarios/prototype.toml", ["run.duration=12.0"]),
    "prototype-ca": ("scenarios/prototype.toml", ["run.duration=12.0", "traffic.source=ca", "traffic.step=1.0"]),
    "moving-force": ("scenarios/verification/moving_force_beam.toml", []),
    "sprung-mass": ("scenarios/verification/sprung_mass_beam.toml", []),
}

VOLATILE_ATTRS = {"created", "wall_time_s", "realtime_factor", "cosim_version", "us_per_step_traffic",
                  "us_per_step_contact", "us_per_step_solve", "us_per_step_recorders", "us_per_step_deck",
                  "us_per_step_correction", "wall_time_loop_s", "checkpoint", "flushes"}


def write(folder: Path, extra: list[str] | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name, (scenario, sets) in CASES.items():
        sets = list(sets) + list(extra or [])
        out = folder / f"{name}.h5"
        cmd = [sys.executable, "-c", "import sys; from cosim.cli import main; sys.exit(main())", "-q", "run", str(ROOT / scenario), "-o", str(out), "--overwrite",
               "--no-figures", "--no-report"]
        for s in sets:
            cmd += ["--set", s]
        print("+", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True, cwd=ROOT)


def compare(a_dir: Path, b_dir: Path) -> int:
    bad = 0
    for name in CASES:
        fa, fb = a_dir / f"{name}.h5", b_dir / f"{name}.h5"
        with h5py.File(fa, "r") as A, h5py.File(fb, "r") as B:
            da, db = file_datasets(A), file_datasets(B)
            common = sorted(set(da) & set(db))
            only_a, only_b = sorted(set(da) - set(db)), sorted(set(db) - set(da))
            diff = [k for k in common if not same_values(da[k][()], db[k][()])]
            attr_diff = []
            for k in ["/"] + common:
                oa, ob = A[k], B[k]
                for key in sorted(set(oa.attrs) & set(ob.attrs)):
                    if key in VOLATILE_ATTRS:
                        continue
                    va, vb = oa.attrs[key], ob.attrs[key]
                    if not same_values(np.asarray(va), np.asarray(vb)):
                        attr_diff.append(f"{k}@{key}")
            print(f"{name}: {len(common)} datasets identical: {len(common) - len(diff)}; differ: {diff or 'none'}; "
                  f"attrs differ: {attr_diff or 'none'}; only in {a_dir.name}: {only_a or 'none'}; "
                  f"only in {b_dir.name}: {only_b or 'none'}")
            bad += len(diff) + len(attr_diff)
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write")
    w.add_argument("folder", type=Path)
    w.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario override for every case (repeatable)")
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = ap.parse_args()
    if args.cmd == "write":
        write(args.folder, args.sets)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    raise SystemExit(main())
