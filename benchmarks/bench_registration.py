"""Scan to pose: iiir's registration against Open3D's tutorial pipeline, side by side.

The reference is Open3D's tutorial pipeline with its settings (FPFH
features, RANSAC on feature matches with 100000 iterations and 0.999
confidence, then point-to-plane ICP), which is also the paper's method. It
gets what iiir's methods get: the same cleaned scan, voxel, viewpoint (the
scan's normals face it) and the model's own outward normals; it is timed from
the cleaning on, without any verification (it gives no status). Where a scan
comes without a viewpoint, the reference's time includes estimating it as iiir
does, the scan's noise estimate included (its normals are fitted over a few
noise stds). iiir is ``register()``, verification (the status) included. Model
preparation (scan-independent samples, features, grids and symmetries) is
warmed up for both and not timed.

Two sets, in one run:

- twin scans of every library part, with the twin cell's belt given to iiir
  (the belt prior): per part the median times, errors and statuses; the
  plate's median target and rotation errors; ``speedup: X``, the reference's
  median time over iiir's (the last line);
- depth-camera-twin scans (a second scanner model, no belt, no viewpoint),
  registered by iiir's general method: ``speedup_no_belt: X``.

Beside the twin's times, what iiir's status costs alone: ``register()`` with the belt
prior's search replaced by the true pose as its one hypothesis (refined, its rivals and
twins ruled out, graded as ever; a lower bound on any search's time, which the truth makes
no real cell's), printed as ``grading alone: X ms, Y of the reference``.

Usage: python benchmarks/bench_registration.py [--scans N]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from unittest import mock

import numpy as np

from iiir.parts.library import list_parts
from iiir.registration import model_symmetries, pose_errors, quiet_open3d, register
from iiir.registration.methods import METHODS
from iiir.registration.problem import Proposal
from iiir.studies import registration as ev


def run(scans, models, belt: bool):
    rows = []
    for k, ls in enumerate(scans):
        model = models[ls.model]
        T_ref, t_ref = ev.reference_pose(model, ls, k)
        t0 = time.perf_counter()
        res = register(
            model,
            ls.points,
            "prior" if belt else None,
            seed=k,
            belt2scanner=ls.belt2scanner if belt else None,
            viewpoint=ls.viewpoint,
        )
        t_iiir = time.perf_counter() - t0
        sym = model_symmetries(model)
        e_ref = pose_errors(T_ref, ls.truth, model, ls.target, sym)
        e_iiir = pose_errors(res.model2scanner, ls.truth, model, ls.target, sym)
        rows.append((ls.model, t_ref, t_iiir, e_ref, e_iiir, res.status))
    return rows


def grading_alone(scans, models) -> list[float]:
    """Each twin scan's ``register()`` time with the belt prior proposing the true pose alone."""
    times = []
    for k, ls in enumerate(scans):
        alone = replace(
            METHODS["prior"], propose=lambda pr, T=ls.truth: Proposal([T], contenders=1)
        )
        with mock.patch.dict(METHODS, {"prior": alone}):
            t0 = time.perf_counter()
            register(
                models[ls.model],
                ls.points,
                "prior",
                seed=k,
                belt2scanner=ls.belt2scanner,
                viewpoint=ls.viewpoint,
            )
            times.append(time.perf_counter() - t0)
    return times


def right(e):
    return e.rotation_deg < ev.RIGHT_DEG and e.translation_mm < ev.RIGHT_MM


def report(rows, label):
    print(f"\n{label}")
    print(f"{'part':14s} {'ref ms':>8s} {'iiir ms':>8s}   reference rot/target   iiir rot/target")
    for name in sorted({r[0] for r in rows}):
        sub = [r for r in rows if r[0] == name]
        med = {k: np.median([r[i] for r in sub]) * 1e3 for k, i in (("ref", 1), ("iiir", 2))}
        print(
            f"{name:14s} {med['ref']:8.1f} {med['iiir']:8.1f}   "
            f"{np.median([r[3]['rotation_deg'] for r in sub]):7.2f} deg "
            f"{np.median([r[3]['target_mm'] for r in sub]):6.2f} mm"
            f"   {np.median([r[4]['rotation_deg'] for r in sub]):5.2f} deg "
            f"{np.median([r[4]['target_mm'] for r in sub]):5.2f} mm   right "
            f"{np.mean([right(r[3]) for r in sub]):.0%} / {np.mean([right(r[4]) for r in sub]):.0%}"
            f", iiir ok {np.mean([r[5] == 'ok' for r in sub]):.0%}"
        )
    wrong_ok = sum(1 for r in rows if r[5] == "ok" and not right(r[4]))
    print(
        f"right pose (10 deg, 10 mm): reference {np.mean([right(r[3]) for r in rows]):.0%}, iiir "
        f"{np.mean([right(r[4]) for r in rows]):.0%}; iiir ok and right "
        f"{np.mean([r[5] == 'ok' and right(r[4]) for r in rows]):.0%}; iiir wrong poses "
        f"reported ok: {wrong_ok} of {len(rows)}"
    )
    t_ref = np.median([r[1] for r in rows])
    t_iiir = np.median([r[2] for r in rows])
    print(f"median time: reference {t_ref * 1e3:.1f} ms, iiir {t_iiir * 1e3:.1f} ms")
    return t_ref / t_iiir


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=5, help="scans per part and set (default 5)")
    args = parser.parse_args()
    parts = list_parts()
    twin = list(ev.twin_scans(parts, range(args.scans)))
    depth = list(ev.depth_scans(parts, range(args.scans), world_share=0.0))
    models = ev.study_models(parts)
    with quiet_open3d():  # warm up the model caches of both, untimed
        for name, model in models.items():
            warm = next(ls for ls in twin if ls.model == name)
            register(model, warm.points, "prior", belt2scanner=warm.belt2scanner)
            register(model, warm.points)
            ev.reference_pose(model, warm, 0)
    rows = run(twin, models, belt=True)
    speedup = report(rows, "twin scans, the cell's belt given (prior)")
    t_grade, t_ref = np.median(grading_alone(twin, models)), np.median([r[1] for r in rows])
    print(f"grading alone: {t_grade * 1e3:.1f} ms, {t_grade / t_ref:.3f} of the reference")
    plate = [r for r in rows if r[0] == "plate"]
    print(
        f"plate median error: reference {np.median([r[3]['target_mm'] for r in plate]):.3f} mm "
        f"{np.median([r[3]['rotation_deg'] for r in plate]):.3f} deg; iiir "
        f"{np.median([r[4]['target_mm'] for r in plate]):.3f} mm "
        f"{np.median([r[4]['rotation_deg'] for r in plate]):.3f} deg"
    )
    no_belt = report(run(depth, models, belt=False), "depth-camera scans, no belt (general)")
    print(f"speedup_no_belt: {no_belt:.2f}")
    print(f"speedup: {speedup:.2f}")


if __name__ == "__main__":
    main()
