"""Scan-to-pose over the part library: iiir's registration against Open3D's reference pipeline.

The reference is Open3D's tutorial pipeline with its settings (FPFH features,
RANSAC on feature matches with 100000 iterations and 0.999 confidence, then
point-to-plane ICP), which is also the paper's method; it is timed without
any verification. iiir is ``register(..., method="prior")``, verification
(the status) included. Both run on the same twin scans in the same run, at
the same voxel size (4 mm); model preparation (samples and features of the
model, scan-independent) is warmed up for both and not timed. Prints the
median time of each, their ratio, both accuracies and success rates; the last
line is ``speedup: X`` (reference median over iiir median).

Usage: python benchmarks/bench_registration.py [--scans N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from iiir.parts import list_parts, load_part
from iiir.registration import Model, paper_pipeline, pose_errors, register
from iiir.scanner import ScannerModel, scan_part

SYMMETRIC = {"box"}


def success(e: dict) -> bool:
    """Within 2 degrees and 2 mm of the truth at the part's inspection target."""
    return e["rotation_deg"] < 2.0 and e["target_mm"] < 2.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=5, help="scans per part (default 5)")
    args = parser.parse_args()
    scanner = ScannerModel()
    rows = []
    for name in list_parts():
        part = load_part(name)
        model = Model.from_part(part)
        warm = scan_part(part, seed=999).points_in_scanner
        register(model, warm)
        paper_pipeline(model, warm)
        for seed in range(args.scans):
            scan = scan_part(part, seed=seed)
            pts = scan.points_in_scanner
            t0 = time.perf_counter()
            ref = paper_pipeline(model, pts, seed=seed)
            t_ref = time.perf_counter() - t0
            t0 = time.perf_counter()
            res = register(
                model,
                pts,
                "prior",
                seed=seed,
                viewpoint=scan.viewpoints_in_scanner,
                noise_mm=scanner.depth_noise(pts),
            )
            t_iiir = time.perf_counter() - t0
            e_ref = pose_errors(ref, scan.model2scanner, model, part.target_in_model)
            e_iiir = pose_errors(res.model2scanner, scan.model2scanner, model, part.target_in_model)
            rows.append((name, t_ref, t_iiir, e_ref, e_iiir, res.status))
    print(f"{'part':14s} {'ref ms':>8s} {'iiir ms':>8s}   reference rot/target   iiir rot/target")
    for name in list_parts():
        sub = [r for r in rows if r[0] == name]
        med = {k: np.median([r[i] for r in sub]) * 1e3 for k, i in (("ref", 1), ("iiir", 2))}
        ref_rot = np.median([r[3]["rotation_deg"] for r in sub])
        ref_tgt = np.median([r[3]["target_mm"] for r in sub])
        rot = np.median([r[4]["rotation_deg"] for r in sub])
        tgt = np.median([r[4]["target_mm"] for r in sub])
        ok_ref = np.mean([success(r[3]) for r in sub])
        ok_iiir = np.mean([success(r[4]) and r[5] == "ok" for r in sub])
        statuses = ",".join(sorted({r[5] for r in sub}))
        print(
            f"{name:14s} {med['ref']:8.1f} {med['iiir']:8.1f}   "
            f"{ref_rot:7.2f} deg {ref_tgt:6.2f} mm"
            f"   {rot:5.2f} deg {tgt:5.2f} mm   success {ok_ref:.0%} / {ok_iiir:.0%} ({statuses})"
        )
    asym = [r for r in rows if r[0] not in SYMMETRIC]
    print(
        f"success on non-symmetric parts (2 deg, 2 mm; iiir also status ok): reference "
        f"{np.mean([success(r[3]) for r in asym]):.0%}, iiir "
        f"{np.mean([success(r[4]) and r[5] == 'ok' for r in asym]):.0%}"
    )
    wrong_ok = sum(
        1 for r in rows if r[5] == "ok" and (r[4]["rotation_deg"] > 5 or r[4]["target_mm"] > 5)
    )
    imprecise = sum(1 for r in rows if r[5] == "ok" and not success(r[4])) - wrong_ok
    print(
        f"iiir poses reported ok but wrong (beyond 5 deg or 5 mm): {wrong_ok} of {len(rows)}; "
        f"ok but less precise than 2 deg / 2 mm: {imprecise}"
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
