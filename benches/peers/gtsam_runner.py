#!/usr/bin/env python3
"""GTSAM peer: optimise a g2o pose graph with Levenberg-Marquardt, print one JSON line.

    python3 benches/peers/gtsam_runner.py DATA.g2o [--max-iterations 100]
        [--relative-tolerance 1e-6] [--output OUT.g2o]

- Loads with gtsam.readG2o (3D when the file has VERTEX_SE3:QUAT / EDGE_SE3:QUAT).
  GTSAM's BetweenFactor error is Log(z^-1 xi^-1 xj) weighted by the file's information
  (readG2o permutes the 3D information into GTSAM's (rotation, translation) order):
  the "lie" convention. chi2 = sum e^T Omega e = 2 * graph.error (GTSAM halves it).
- The first pose is held fixed by a NonlinearEqualityPose2/3 factor, which is not part
  of the graph whose chi2 is reported (it is zero at the fixed value anyway).
- Stopping: relativeErrorTol = --relative-tolerance (stop when the decrease of the error
  is <= tol * error, like Ceres' function_tolerance), absoluteErrorTol = 0 and
  errorTol = 0 (disabled; Ceres has no absolute test), maxIterations. Everything else is
  GTSAM's default (multifrontal Cholesky, COLAMD ordering, lambdaInitial 1e-5, x10).
- Single thread: the PyPI wheel is built without TBB and without OpenMP (its libgtsam
  links neither), so optimize() runs on one thread; the BLAS/OpenMP thread variables
  are still pinned to 1 below, before numpy is imported.
- solve_seconds times optimizer.optimize() only; peak_rss_mb is ru_maxrss of this process.
"""
import argparse
import importlib.metadata
import json
import os
import resource
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "TBB_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import gtsam  # noqa: E402  (after the thread variables)


def is_3d(path):
    with open(path) as f:
        for line in f:
            tag = line.split(maxsplit=1)[0] if line.strip() else ""
            if tag in ("VERTEX_SE3:QUAT", "EDGE_SE3:QUAT"):
                return True
            if tag in ("VERTEX_SE2", "EDGE_SE2"):
                return False
    raise SystemExit(f"{path}: no VERTEX/EDGE line found")


def write_g2o(input_path, values, three_d, output_path):
    """Optimised vertices at full precision (gtsam.writeG2o prints 6 digits), edges as read."""
    with open(output_path, "w") as out:
        for key in sorted(values.keys()):
            if three_d:
                p = values.atPose3(key)
                t, q = p.translation(), p.rotation().toQuaternion()
                nums = [*t, q.x(), q.y(), q.z(), q.w()]
                out.write(f"VERTEX_SE3:QUAT {key} " + " ".join(repr(float(x)) for x in nums) + "\n")
            else:
                p = values.atPose2(key)
                out.write(f"VERTEX_SE2 {key} {p.x()!r} {p.y()!r} {p.theta()!r}\n")
        with open(input_path) as f:
            out.writelines(l for l in f if l.startswith("EDGE_"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("--max-iterations", type=int, default=100)
    ap.add_argument("--relative-tolerance", type=float, default=1e-6)
    ap.add_argument("--output", help="write the optimised graph here (g2o)")
    args = ap.parse_args()

    three_d = is_3d(args.input)
    graph, initial = gtsam.readG2o(args.input, three_d)
    first = min(initial.keys())
    if three_d:
        anchor = gtsam.NonlinearEqualityPose3(first, initial.atPose3(first))
    else:
        anchor = gtsam.NonlinearEqualityPose2(first, initial.atPose2(first))
    anchored = gtsam.NonlinearFactorGraph()
    anchored.push_back(graph)
    anchored.add(anchor)

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(args.max_iterations)
    params.setRelativeErrorTol(args.relative_tolerance)
    params.setAbsoluteErrorTol(0.0)
    params.setErrorTol(0.0)
    optimizer = gtsam.LevenbergMarquardtOptimizer(anchored, initial, params)
    t0 = time.perf_counter()
    result = optimizer.optimize()
    solve_seconds = time.perf_counter() - t0

    if args.output:
        write_g2o(args.input, result, three_d, args.output)
    print(json.dumps({
        "library": "gtsam",
        "version": importlib.metadata.version("gtsam"),
        "dataset": os.path.basename(args.input),
        "convention": "lie",
        "poses": initial.size(),
        "edges": graph.size(),
        "initial_chi2": 2.0 * graph.error(initial),
        "final_chi2": 2.0 * graph.error(result),
        "iterations": optimizer.iterations(),
        "solve_seconds": solve_seconds,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "threads": 1,
    }))


if __name__ == "__main__":
    main()
