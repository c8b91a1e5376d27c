#!/usr/bin/env python3
"""Scale benchmark: sextant's defaults on synthetic grids of 10k, 100k and 1M poses.

    cargo build --release                       # the sextant binary
    python3 benches/scale.py [--poses 10000,100000,1000000] [--dims 2,3] [--threads 1]
        [--keep DIR] [--json-out scale.json] [--sextant target/release/sextant]

For each size and dimension it writes a grid with `sextant generate grid --poses N
[--three-d]` (a square lattice swept row by row, each pose closing loops to its visited
neighbours; 3D stacks 4 such layers, so about 2N edges in 2D and 2.7N in 3D; vertices
are the odometry chained from the origin), then runs `sextant optimize FILE --json` with
no other flag under `/usr/bin/time -f %M` (peak RSS). One run at a time; nothing else
should run on the machine. The table gives the iterations, the start's seconds
(`init_seconds`: `--init auto` picks the chordal relaxation on these drifted guesses), the
optimiser's seconds (`solve_seconds`, as in benches/peers/compare.py), the whole program's,
its peak memory, and the solve time per edge, in all and without the sparse factorisation.
The factorisation of a planar lattice's normal equations costs Θ(n^1.5) flops in any
elimination order (Hoffman, Martin & Rose 1973; nested dissection attains it, George 1973),
so only the rest can grow linearly in the edges.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "peers"))
from compare import run  # noqa: E402  (the peers' runner: /usr/bin/time, timeout, JSON)

ROOT = Path(__file__).resolve().parent.parent
HEAD = ("| grid | poses | edges | iterations | final χ² | init [s] | solve [s] | of which "
        "factorising [s] | total [s] | peak RSS [MB] | solve [µs] / edge | the rest of the "
        "solve [µs] / edge |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", default="10000,100000,1000000")
    ap.add_argument("--dims", default="2,3")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=3600)
    ap.add_argument("--keep", type=Path, help="write the grids here (default: a temporary dir)")
    ap.add_argument("--json-out", type=Path)
    ap.add_argument("--sextant", type=Path, default=ROOT / "target/release/sextant")
    args = ap.parse_args()
    if not args.sextant.exists():
        sys.exit(f"scale.py: no sextant binary at {args.sextant} (cargo build --release)")
    env = dict(os.environ, RAYON_NUM_THREADS=str(args.threads))
    tmp = None if args.keep else tempfile.TemporaryDirectory()
    folder = args.keep or Path(tmp.name)
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for dim in (int(d) for d in args.dims.split(",")):
        for poses in (int(p) for p in args.poses.split(",")):
            path = folder / f"grid{dim}d_{poses}.g2o"
            generate = [args.sextant, "generate", "grid", "--poses", str(poses), "-o", path]
            if dim == 3:
                generate.append("--three-d")
            if not path.exists():
                subprocess.run(list(map(str, generate)), check=True, capture_output=True)
            cmd = [args.sextant, "optimize", path, "--json", "--threads", args.threads]
            record, rss_mb, error = run(cmd, args.timeout, env)
            rows.append({"dim": dim, "poses": poses, "record": record, "peak_rss_mb": rss_mb,
                         "error": error})
            print(line(rows[-1]), file=sys.stderr, flush=True)
    print(HEAD)
    for r in rows:
        print(line(r))
    if args.json_out:
        args.json_out.write_text(json.dumps(rows, indent=1))


def line(r):
    """One markdown row of the table: "the rest" is the solve without the linear solver
    (evaluating, assembling, the structure), the part that should grow linearly in the edges."""
    head = f"| {r['dim']}D | {r['poses']} |"
    if r["error"]:
        return f"{head} {r['error']} | | | | | | | | | |"
    d = r["record"]
    edges, solve, factor = d["factors"], d["solve_seconds"], d["linear_solver_seconds"]
    return (f"{head} {edges} | {d['iterations']} | {d['final_chi2']:.6g} | "
            f"{d['init_seconds']:.2f} | {solve:.2f} | {factor:.2f} | {d['total_seconds']:.2f} | "
            f"{r['peak_rss_mb']:.0f} | {1e6 * solve / edges:.1f} | "
            f"{1e6 * (solve - factor) / edges:.1f} |")


if __name__ == "__main__":
    main()
