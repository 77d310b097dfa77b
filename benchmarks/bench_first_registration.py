"""A new process's first registration against a CAD model, as each ``iiir register`` call makes
it: iiir without and with the model's preparation on disk, against Open3D's tutorial pipeline.

Each library part's mesh is given as a user's file gives it (``Model.from_mesh``, not a
library part), with one depth-camera-twin scan (no viewpoint, no belt). Every mode runs in
processes of its own, each model new to it, so what the model alone gives is worked out in
the timed call:

- ``reference``: Open3D's FPFH + RANSAC + ICP, its model features included (as
  ``iiir.studies.registration.reference_pose`` runs it: the same cleaning and voxel as iiir);
- ``iiir, no file``: ``register()`` with ``IIIR_CACHE_DIR=off``;
- ``iiir, file``: ``register()`` reading the files an earlier process wrote (one untimed
  process writes them first, into a temporary folder).

Prints each part's times, the medians, and ``first_no_file: X`` and ``first_with_file: X``:
the reference's median time over iiir's. Times are ``seconds`` of the result (the call's own
time; the processes' imports are not counted for either).

Usage: python benchmarks/bench_first_registration.py [--rounds N]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

#: One process's work: each part's time in one mode, as JSON.
CHILD = """
import json, sys, time
from iiir.studies import registration as ev
from iiir.parts.library import list_parts, load_part
from iiir.registration import Model, quiet_open3d, register
mode, out = sys.argv[1], {}
for name in list_parts():
    ls = next(ev.depth_scans([name], [0], world_share=0.0))
    part = load_part(name)
    model = Model.from_mesh(name, part.vertices, part.triangles)
    with quiet_open3d():
        if mode == "reference":
            out[name] = ev.reference_pose(model, ls, 0)[1]
        else:
            res = register(model, ls.points)
            out[name] = [res.seconds, res.status]
print(json.dumps(out))
"""


def child(mode: str, cache: str) -> dict:
    env = {**os.environ, "IIIR_CACHE_DIR": cache}
    run = subprocess.run(
        [sys.executable, "-c", CHILD, mode],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(run.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2, help="processes per mode (default 2)")
    args = parser.parse_args()
    times: dict[str, dict[str, list[float]]] = {"reference": {}, "no file": {}, "file": {}}
    with tempfile.TemporaryDirectory() as folder:
        child("iiir", folder)  # writes the files, untimed
        for _ in range(args.rounds):  # the modes interleaved: the machine's load alike
            for mode, cache in (("reference", "off"), ("no file", "off"), ("file", folder)):
                for name, t in child("reference" if mode == "reference" else "iiir", cache).items():
                    times[mode].setdefault(name, []).append(t if mode == "reference" else t[0])
    print(f"{'part':14s} {'reference ms':>13s} {'iiir, no file':>14s} {'iiir, file':>11s}")
    for name in times["reference"]:
        row = [np.median(times[m][name]) * 1e3 for m in ("reference", "no file", "file")]
        print(f"{name:14s} {row[0]:13.0f} {row[1]:14.0f} {row[2]:11.0f}")
    med = {m: float(np.median([np.median(v) for v in times[m].values()])) for m in times}
    print(
        f"median over the parts: reference {med['reference'] * 1e3:.0f} ms, iiir without the "
        f"file {med['no file'] * 1e3:.0f} ms, with it {med['file'] * 1e3:.0f} ms"
    )
    print(f"first_no_file: {med['reference'] / med['no file']:.2f}")
    print(f"first_with_file: {med['reference'] / med['file']:.2f}")


if __name__ == "__main__":
    main()
