#!/usr/bin/env python3
"""Bundle adjustment scale benchmark: synthetic BAL problems of 10k to 1M observations.

    cargo build --release -p sextant-slam --bin sextant      # the sextant binary
    python3 benches/ba_scale.py [--max-observations 1000000]
        [--solvers iterative-schur,sparse-schur] [--sparse-max-observations 300000]
        [--view-arc 90] [--max-iterations 50] [--threads 1] [--timeout 1800]
        [--keep DIR] [--json-out ba_scale.json] [--sextant target/release/sextant]

For each size it writes a problem with `sextant generate bal --cameras C --points P
--views-per-point 4 --view-arc 90` (C cameras on a circle of radius 6 looking at P points
uniform in the cube [-1, 1]^3, each point seen by 4 cameras drawn at random from a quarter of
the circle, pixel noise of 0.5 px, a perturbed start; `sextant_slam::ba::synthetic_bal`): 10,
30, 100, 300 and 1000 cameras with 2500 to 250000 points, so 10k, 30k, 100k, 300k and 1M
observations. The fixed arc keeps each point's baseline, and the conditioning, the same at
every size; `--view-arc 0` takes consecutive cameras instead, whose baselines shrink as
1/cameras and whose camera graph is a chain, so the conjugate-gradient steps of
iterative-schur grow with the size. It then runs, one at a time,
`sextant ba FILE --linear-solver S --threads 1 --max-iterations N --json` for each solver S
under `/usr/bin/time -f %M` (peak RSS); sparse-schur only up to --sparse-max-observations, as
its reduced camera system fills in (a quarter circle links each camera to about half the
others). Nothing else should run on the machine. The table
gives the iterations, the final RMS reprojection error (the truth's is the pixel noise, about
0.5 px), the optimiser's seconds (`solve_seconds`), the whole program's, its peak memory, and
the solve time per observation and iteration: with a fixed number of conjugate-gradient steps
the cost of an iterative-schur iteration is linear in the observations, so that column stays
flat where the growth is linear. Below the table, the slope of log(solve time per iteration)
against log(observations), a least-squares fit over the sizes, is that growth's exponent.
The binary is --sextant, else $SEXTANT_BIN, else target/release/sextant.
--max-observations 100000 runs only the sizes up to 100k observations (a quick check).
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "peers"))
from compare import run  # noqa: E402  (the peers' runner: /usr/bin/time, timeout, JSON)

ROOT = Path(__file__).resolve().parent.parent
VIEWS = 4
CAMERAS = (10, 30, 100, 300, 1000)
# 250 points per camera with 4 views each: 1000 observations per camera
POINTS_PER_CAMERA = 250
HEAD = ("| solver | cameras | points | observations | iterations | final RMS [px] | solve [s] | "
        "total [s] | peak RSS [MB] | solve [µs] / observation / iteration |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max-observations", type=int, default=1_000_000,
                    help="run only the sizes with at most this many observations")
    ap.add_argument("--solvers", default="iterative-schur,sparse-schur",
                    help="comma-separated `sextant ba --linear-solver` values")
    ap.add_argument("--sparse-max-observations", type=int, default=300_000,
                    help="run sparse-schur only on the sizes with at most this many observations")
    ap.add_argument("--view-arc", type=float, default=90.0,
                    help="degrees of the circle a point's cameras spread over (0: consecutive)")
    ap.add_argument("--max-iterations", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=1800)
    ap.add_argument("--keep", type=Path, help="write the problems here (default: a temporary dir)")
    ap.add_argument("--json-out", type=Path)
    ap.add_argument("--sextant", type=Path,
                    default=Path(os.environ.get("SEXTANT_BIN", ROOT / "target/release/sextant")))
    args = ap.parse_args()
    if not args.sextant.exists():
        sys.exit(f"ba_scale.py: no sextant binary at {args.sextant} (cargo build --release)")
    sizes = [c for c in CAMERAS if c * POINTS_PER_CAMERA * VIEWS <= args.max_observations]
    if not sizes:
        sys.exit(f"ba_scale.py: no size has at most {args.max_observations} observations "
                 f"(the smallest has {CAMERAS[0] * POINTS_PER_CAMERA * VIEWS})")
    env = dict(os.environ, RAYON_NUM_THREADS=str(args.threads))
    tmp = None if args.keep else tempfile.TemporaryDirectory()
    folder = args.keep or Path(tmp.name)
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for solver in args.solvers.split(","):
        for cameras in sizes:
            observations = cameras * POINTS_PER_CAMERA * VIEWS
            if solver == "sparse-schur" and observations > args.sparse_max_observations:
                rows.append({"solver": solver, "cameras": cameras, "record": None,
                             "peak_rss_mb": None, "error": "skipped (--sparse-max-observations "
                             f"{args.sparse_max_observations})"})
                continue
            path = problem(args, folder, cameras)
            cmd = [args.sextant, "ba", path, "--linear-solver", solver, "--threads", args.threads,
                   "--max-iterations", args.max_iterations, "--json"]
            record, rss_mb, error = run(cmd, args.timeout, env)
            rows.append({"solver": solver, "cameras": cameras, "record": record,
                         "peak_rss_mb": rss_mb, "error": error})
            print(line(rows[-1]), file=sys.stderr, flush=True)
    print(HEAD)
    for r in rows:
        print(line(r))
    print()
    for solver in args.solvers.split(","):
        print(growth(solver, [r for r in rows if r["solver"] == solver and not r["error"]]))
        print()
    if args.json_out:
        args.json_out.write_text(json.dumps(rows, indent=1))


def problem(args, folder, cameras):
    """The BAL file of `cameras` cameras, generated unless it is there (--keep)."""
    points = cameras * POINTS_PER_CAMERA
    path = folder / f"synthetic_{cameras}_{points}_{VIEWS}_{args.view_arc:g}_{args.seed}.bal"
    if not path.exists():
        cmd = [args.sextant, "generate", "bal", "--cameras", cameras, "--points", points,
               "--views-per-point", VIEWS, "--view-arc", args.view_arc, "--seed", args.seed,
               "-o", path]
        subprocess.run(list(map(str, cmd)), check=True, capture_output=True)
    return path


def per_iteration(d):
    """Solve seconds per iteration (a run of 0 iterations counts as 1)."""
    return d["solve_seconds"] / max(d["iterations"], 1)


def line(r):
    """One markdown row of the table."""
    head = f"| {r['solver']} | {r['cameras']} |"
    if r["error"]:
        return f"{head} {r['error']} |" + " |" * 7
    d = r["record"]
    obs = d["observations"]
    return (f"{head} {d['points']} | {obs} | {d['iterations']} | {d['final_rms']:.4f} | "
            f"{d['solve_seconds']:.2f} | {d['total_seconds']:.2f} | {r['peak_rss_mb']:.0f} | "
            f"{1e6 * per_iteration(d) / obs:.2f} |")


def growth(solver, rows):
    """The least-squares slope of log(solve seconds per iteration) on log(observations)."""
    if len(rows) < 2:
        return f"{solver}: too few sizes for a growth exponent"
    xs = [math.log(r["record"]["observations"]) for r in rows]
    ys = [math.log(per_iteration(r["record"])) for r in rows]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    slope = (sum((x - mx) * (y - my) for x, y in zip(xs, ys))
             / sum((x - mx) ** 2 for x in xs))
    return (f"{solver}: solve time per iteration grows as observations^{slope:.2f} "
            f"(log-log least squares over {len(rows)} sizes)")


if __name__ == "__main__":
    main()
