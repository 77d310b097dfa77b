"""Scan-to-pose over the part library: iiir's registration against Open3D's reference pipeline.

The reference is Open3D's tutorial pipeline with its settings (FPFH features,
RANSAC on feature matches with 100000 iterations and 0.999 confidence, then
point-to-plane ICP), the same as the paper's method, timed without the
verification iiir adds. iiir is ``register(..., method="prior")`` with its
verification (the status). Both run on the same twin scans, in the same run;
model preparation (samples, features of the model) is cached for both and
not timed. Prints the median time of each, their ratio, and both accuracies;
the last line is ``speedup: X`` (reference median over iiir median).

Usage: python benchmarks/bench_registration.py [--scans N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from iiir.parts import list_parts, load_part
from iiir.registration import Model, paper_pipeline, pose_errors, register
from iiir.scanner import scan_part

SYMMETRIC = {"box"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=5, help="scans per part (default 5)")
    args = parser.parse_args()
    rows = []
    for name in list_parts():
        part = load_part(name)
        model = Model.from_part(part)
        register(model, scan_part(part, seed=999).points_in_scanner)  # warm the caches
        paper_pipeline(model, scan_part(part, seed=999).points_in_scanner)
        for seed in range(args.scans):
            scan = scan_part(part, seed=seed)
            t0 = time.perf_counter()
            ref = paper_pipeline(model, scan.points_in_scanner, seed=seed)
            t_ref = time.perf_counter() - t0
            t0 = time.perf_counter()
            res = register(
                model,
                scan.points_in_scanner,
                "prior",
                seed=seed,
                viewpoint=scan.viewpoints_in_scanner,
            )
            t_iiir = time.perf_counter() - t0
            e_ref = pose_errors(ref, scan.model2scanner, model, part.target_in_model)
            e_iiir = pose_errors(res.model2scanner, scan.model2scanner, model, part.target_in_model)
            rows.append((name, t_ref, t_iiir, e_ref, e_iiir, res.status))
    print(
        f"{'part':14s} {'ref ms':>8s} {'iiir ms':>8s} {'ref rot/tgt':>16s} {'iiir rot/tgt':>16s} status"
    )
    for name in list_parts():
        sub = [r for r in rows if r[0] == name]
        t_ref = np.median([r[1] for r in sub]) * 1e3
        t_iiir = np.median([r[2] for r in sub]) * 1e3
        ref_acc = (
            np.median([r[3]["rotation_deg"] for r in sub]),
            np.median([r[3]["target_mm"] for r in sub]),
        )
        iiir_acc = (
            np.median([r[4]["rotation_deg"] for r in sub]),
            np.median([r[4]["target_mm"] for r in sub]),
        )
        statuses = ",".join(sorted({r[5] for r in sub}))
        print(
            f"{name:14s} {t_ref:8.1f} {t_iiir:8.1f} {ref_acc[0]:7.2f}d/{ref_acc[1]:6.2f}mm "
            f"{iiir_acc[0]:7.2f}d/{iiir_acc[1]:6.2f}mm {statuses}"
        )

    def success(e):  # within 2 deg and 2 mm of the truth at the target
        return e["rotation_deg"] < 2.0 and e["target_mm"] < 2.0

    asym = [r for r in rows if r[0] not in SYMMETRIC]
    print(
        f"success on non-symmetric parts (2 deg, 2 mm): reference "
        f"{np.mean([success(r[3]) for r in asym]):.0%}, iiir "
        f"{np.mean([success(r[4]) and r[5] == 'ok' for r in asym]):.0%} (status ok and correct)"
    )
    plate = [r for r in rows if r[0] == "plate"]
    print(
        f"plate median error: reference {np.median([r[3]['target_mm'] for r in plate]):.3f} mm "
        f"{np.median([r[3]['rotation_deg'] for r in plate]):.3f} deg; iiir "
        f"{np.median([r[4]['target_mm'] for r in plate]):.3f} mm "
        f"{np.median([r[4]['rotation_deg'] for r in plate]):.3f} deg"
    )
    t_ref = np.median([r[1] for r in rows])
    t_iiir = np.median([r[2] for r in rows])
    print(f"median time: reference {t_ref * 1e3:.1f} ms, iiir {t_iiir * 1e3:.1f} ms")
    print(f"speedup: {t_ref / t_iiir:.2f}")


if __name__ == "__main__":
    main()
