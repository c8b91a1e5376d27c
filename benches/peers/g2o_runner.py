#!/usr/bin/env python3
"""g2o peer: optimise a g2o pose graph with g2o's Gauss-Newton or Levenberg-Marquardt, print one JSON line.

    python3 benches/peers/g2o_runner.py DATA.g2o [--algorithm gn|lm] [--max-iterations 100]
        [--relative-tolerance 1e-6] [--linear-solver eigen|pcg|dense] [--output OUT.g2o]
        [--verbose]

Runs on the PyPI wheel g2opy==2.3.0 (g2o's own nanobind bindings, `import g2opy`; install.sh).
- Errors: g2o's own EdgeSE2 / EdgeSE3 (the "g2o" convention, as sextant --error g2o and the
  Ceres runner): e = toVector(Z^-1 Xi^-1 Xj), in 3D (t, q.vec) with q.w >= 0.
  chi2 = sum e^T Omega e over all edges (no 1/2): each edge's computeError() and chi2(),
  the same sum as SparseOptimizer.chi2() once the errors are computed.
- Solver: BlockSolverSE2 (3x3 pose blocks) or BlockSolverSE3 (6x6) on LinearSolverEigenSE2/SE3,
  i.e. Eigen's SimplicialLLT with an AMD ordering computed on the block structure: the best
  sparse direct solver the wheel has (it is built without CHOLMOD and CSparse; config.h).
  --linear-solver pcg (LinearSolverPCG, iterative) or dense (LinearSolverDense) are options.
- Start: the file's vertices. A file without vertices (edges only) starts where sextant's
  default (--init file) does (a file with only some vertices, which sextant's reader
  rejects, is completed the same way, from the anchor's vertex): poses composed along a
  spanning tree grown from the anchor by a 0-1 breadth-first search in which odometry edges
  (j = i + 1) cost 0 and loop closures 1 (sextant's init::spanning_tree), written with the
  edges to a temporary file that g2o then loads (g2o's loader needs vertices).
- Gauge: the anchor is held fixed: the file's FIX vertices if it has any, else the pose
  with the smallest id (as sextant and the GTSAM runner do).
- Stopping: g2o's own SparseOptimizerTerminateAction as a post-iteration action, which stops
  after an iteration whose gain (chi2_prev - chi2) / chi2 lies in [0, g); with
  g = tol / (1 - tol) that is chi2_prev - chi2 <= tol * chi2_prev, the rule of the other
  runners and of sextant (relative decrease of the cost <= --relative-tolerance). It compares
  consecutive iterations, so g2o runs at least 2 iterations; a GN step that raises chi2 does
  not stop it. optimize(--max-iterations) otherwise runs every iteration (GN) or stops when
  LM finds no decrease in 10 trials. "iterations" is what optimize() returns (LM's inner
  rejected trials are not counted).
- Single thread: the wheel is built without OpenMP (G2O_OPENMP undefined).
- solve_seconds = initialize_optimization() + optimize() (wall time; file loading, the
  start's computation and the chi2 evaluations before and after are excluded);
  optimize_seconds is optimize() alone. peak_rss_mb is ru_maxrss of this process.
"""
import argparse
import collections
import importlib.metadata
import json
import math
import os
import resource
import sys
import tempfile
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import g2opy  # noqa: E402

POSE_VERTEX = {"VERTEX_SE2": False, "VERTEX_SE3:QUAT": True}
POSE_EDGE = {"EDGE_SE2": False, "EDGE_SE3:QUAT": True}


# --- the start of an edges-only file: sextant's spanning tree -------------------------------

def qmul(a, b):  # quaternions as (x, y, z, w)
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def qrot(q, v):  # R(q) v
    x, y, z, w = q
    tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + y * tz - z * ty,
            v[1] + w * ty + z * tx - x * tz,
            v[2] + w * tz + x * ty - y * tx)


def qnormalize(q):
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


def compose(x, z, three_d):
    """x * z for poses (t, rotation): 2D (x, y, theta), 3D ((x, y, z), (qx, qy, qz, qw))."""
    if three_d:
        (t, q), (tz, qz) = x, z
        r = qrot(q, tz)
        return (t[0] + r[0], t[1] + r[1], t[2] + r[2]), qmul(q, qz)
    c, s = math.cos(x[2]), math.sin(x[2])
    return (x[0] + c * z[0] - s * z[1], x[1] + s * z[0] + c * z[1], x[2] + z[2])


def inverse(z, three_d):
    if three_d:
        t, q = z
        qi = (-q[0], -q[1], -q[2], q[3])
        r = qrot(qi, t)
        return (-r[0], -r[1], -r[2]), qi
    c, s = math.cos(z[2]), math.sin(z[2])
    return (-(c * z[0] + s * z[1]), -(-s * z[0] + c * z[1]), -z[2])


def spanning_tree(ids, given, edges, anchor, three_d):
    """sextant's init::spanning_tree: a 0-1 BFS from the anchor, odometry edges first."""
    adjacent = collections.defaultdict(list)
    for k, (i, j, _) in enumerate(edges):
        adjacent[i].append(k)
        adjacent[j].append(k)
    identity = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)) if three_d else (0.0, 0.0, 0.0)
    poses = {}
    for root in [anchor, *sorted(ids)]:
        if root in poses:
            continue
        if poses:
            print(f"g2o_runner: pose {root} is not connected to the anchor; it starts a new "
                  "component", file=sys.stderr)
        poses[root] = given.get(root, identity)
        queue, done = collections.deque([root]), set()
        while queue:
            cur = queue.popleft()
            if cur in done:
                continue
            done.add(cur)
            x = poses[cur]
            for k in adjacent.get(cur, ()):
                i, j, z = edges[k]
                nxt, forward = (j, True) if i == cur else (i, False)
                if nxt in done:
                    continue
                odometry = j == i + 1
                if nxt not in poses or odometry:
                    poses[nxt] = compose(x, z if forward else inverse(z, three_d), three_d)
                if odometry:
                    queue.appendleft(nxt)
                else:
                    queue.append(nxt)
    return poses


def vertex_line(pid, pose, three_d):
    if three_d:
        t, q = pose
        q = qnormalize(q)
        return "VERTEX_SE3:QUAT %d %s\n" % (pid, " ".join(repr(float(v)) for v in (*t, *q)))
    theta = math.atan2(math.sin(pose[2]), math.cos(pose[2]))
    return "VERTEX_SE2 %d %r %r %r\n" % (pid, float(pose[0]), float(pose[1]), theta)


def scan(path):
    """The file's dimension, pose vertices, pose edges (measurements) and FIX ids."""
    three_d, given, edges, fixed = None, {}, [], []
    with open(path) as f:
        for line in f:
            tok = line.split()
            if not tok:
                continue
            tag = tok[0]
            if tag in POSE_VERTEX or tag in POSE_EDGE:
                d = POSE_VERTEX.get(tag, POSE_EDGE.get(tag))
                if three_d is None:
                    three_d = d
                elif three_d != d:
                    raise SystemExit(f"{path}: mixes 2D and 3D records")
            if tag == "VERTEX_SE2":
                given[int(tok[1])] = tuple(map(float, tok[2:5]))
            elif tag == "VERTEX_SE3:QUAT":
                v = list(map(float, tok[2:9]))
                given[int(tok[1])] = (tuple(v[:3]), qnormalize(v[3:7]))
            elif tag == "EDGE_SE2":
                edges.append((int(tok[1]), int(tok[2]), tuple(map(float, tok[3:6]))))
            elif tag == "EDGE_SE3:QUAT":
                v = list(map(float, tok[3:10]))
                edges.append((int(tok[1]), int(tok[2]), (tuple(v[:3]), qnormalize(v[3:7]))))
            elif tag == "FIX":
                fixed.extend(int(t) for t in tok[1:])
    if three_d is None:
        raise SystemExit(f"{path}: no VERTEX_SE2/SE3:QUAT or EDGE_SE2/SE3:QUAT line")
    return three_d, given, edges, fixed


def with_start(path, tmpdir):
    """`path` itself when every pose has a vertex, else a copy with the spanning-tree start."""
    three_d, given, edges, fixed = scan(path)
    ids = set(given) | {i for i, _, _ in edges} | {j for _, j, _ in edges}
    if all(i in given for i in ids):
        return path, three_d, "file"
    anchor = next((i for i in sorted(set(fixed)) if i in ids), min(ids))
    poses = spanning_tree(ids, given, edges, anchor, three_d)
    start = os.path.join(tmpdir, "start.g2o")
    with open(start, "w") as out, open(path) as f:
        out.writelines(vertex_line(pid, poses[pid], three_d) for pid in sorted(poses))
        out.writelines(l for l in f if l.split()[:1] not in (["VERTEX_SE2"], ["VERTEX_SE3:QUAT"]))
    return start, three_d, "spanning-tree" if not given else "file+spanning-tree"


# --- the optimiser ----------------------------------------------------------------------------

def make_algorithm(three_d, algorithm, linear_solver):
    dim = "SE3" if three_d else "SE2"
    linear = getattr(g2opy, {"eigen": "LinearSolverEigen", "pcg": "LinearSolverPCG",
                             "dense": "LinearSolverDense"}[linear_solver] + dim)()
    block = getattr(g2opy, "BlockSolver" + dim)(linear)
    cls = {"gn": g2opy.OptimizationAlgorithmGaussNewton,
           "lm": g2opy.OptimizationAlgorithmLevenberg}[algorithm]
    names = {"gn": "GaussNewton", "lm": "Levenberg"}
    return cls(block), f"OptimizationAlgorithm{names[algorithm]}", f"BlockSolver{dim}", \
        type(linear).__name__


def write_g2o(opt, input_path, three_d, output_path):
    """Optimised vertices at full precision (SparseOptimizer.save prints 6 digits), edges and
    FIX lines as read."""
    tag = "VERTEX_SE3:QUAT" if three_d else "VERTEX_SE2"
    vertices = opt.vertices()
    with open(output_path, "w") as out:
        for vid in sorted(vertices):
            data = vertices[vid].get_estimate_data()
            out.write(f"{tag} {vid} " + " ".join(repr(float(x)) for x in data) + "\n")
        with open(input_path) as f:
            out.writelines(l for l in f if l.startswith(("EDGE_", "FIX")))


def chi2(opt):
    """sum e^T Omega e over all edges, each error recomputed (SparseOptimizer.chi2() sums the
    cached errors, which are zero before the first computeActiveErrors)."""
    total = 0.0
    for e in opt.edges():
        e.compute_error()
        total += e.chi2()
    return total


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("--algorithm", choices=("gn", "lm"), default="gn")
    ap.add_argument("--max-iterations", type=int, default=100)
    ap.add_argument("--relative-tolerance", type=float, default=1e-6)
    ap.add_argument("--linear-solver", choices=("eigen", "pcg", "dense"), default="eigen")
    ap.add_argument("--output", help="write the optimised graph here (g2o format)")
    ap.add_argument("--verbose", action="store_true", help="g2o's per-iteration log on stderr")
    args = ap.parse_args()
    if not 0 <= args.relative_tolerance < 1:
        raise SystemExit("--relative-tolerance must be in [0, 1)")

    with tempfile.TemporaryDirectory(prefix="g2o_runner_") as tmpdir:
        t_load = time.perf_counter()
        source, three_d, start = with_start(args.input, tmpdir)
        algorithm, alg_name, block_name, linear_name = make_algorithm(
            three_d, args.algorithm, args.linear_solver)
        opt = g2opy.SparseOptimizer()
        opt.set_algorithm(algorithm)
        if not opt.load(source):
            raise SystemExit(f"g2o could not load {args.input}")
        load_seconds = time.perf_counter() - t_load

    vertices = opt.vertices()
    if not vertices:
        raise SystemExit(f"{args.input}: g2o loaded no vertices")
    fixed = sorted(i for i, v in vertices.items() if v.fixed())
    if not fixed:
        anchor = min(vertices)
        vertices[anchor].set_fixed(True)
        fixed = [anchor]
    opt.set_verbose(args.verbose)
    stop = g2opy.SparseOptimizerTerminateAction()
    tol = args.relative_tolerance
    stop.set_gain_threshold(tol / (1.0 - tol))
    opt.add_post_iteration_action(stop)
    initial_chi2 = chi2(opt)

    t0 = time.perf_counter()
    if not opt.initialize_optimization():
        raise SystemExit("g2o: initialize_optimization() failed")
    t1 = time.perf_counter()
    iterations = opt.optimize(args.max_iterations)
    t2 = time.perf_counter()

    if iterations < 0:
        raise SystemExit("g2o: optimize() failed to start")
    if opt.terminate():
        termination = "relative_decrease"
    elif iterations >= args.max_iterations:
        termination = "max_iterations"
    else:  # LM found no decrease (or GN's linear solve failed)
        termination = "algorithm_stopped"
    final_chi2 = chi2(opt)
    if args.output:
        write_g2o(opt, args.input, three_d, args.output)
    print(json.dumps({
        "library": "g2o",
        "version": importlib.metadata.version("g2opy"),
        "build": "g2opy wheel",
        "dataset": os.path.basename(args.input),
        "convention": "g2o",
        "algorithm": args.algorithm,
        "optimization_algorithm": alg_name,
        "block_solver": block_name,
        "linear_solver": linear_name,
        "start": start,
        "fixed": fixed,
        "poses": len(vertices),
        "edges": len(opt.edges()),
        "initial_chi2": initial_chi2,
        "final_chi2": final_chi2,
        "iterations": iterations,
        "termination": termination,
        "solve_seconds": t2 - t0,
        "optimize_seconds": t2 - t1,
        "initialize_seconds": t1 - t0,
        "load_seconds": load_seconds,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "threads": 1,
    }))


if __name__ == "__main__":
    main()
