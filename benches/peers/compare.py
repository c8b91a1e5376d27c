#!/usr/bin/env python3
"""Side-by-side pose-graph benchmark: sextant vs g2o vs Ceres vs GTSAM, markdown tables.

    bash benches/peers/install.sh && bash benches/peers/build.sh   # once
    bash benches/peers/build_g2o.sh                                # optional: g2o from source
    cargo build --release                                          # the sextant binary
    python3 benches/peers/compare.py [--datasets M3500,sphere2500] [--files a.g2o b.g2o]
        [--peers ceres,gtsam,g2o,g2o-source] [--repeat 3] [--threads 1]
        [--json-out results.json] [--sextant target/release/sextant]

For each file it runs, one after another, each under `/usr/bin/time -f %M` (peak RSS in KB,
the last line of stderr) and a timeout:
  sextant optimize FILE --json --threads N                 (its defaults: LM, g2o errors)
  sextant optimize FILE --json --threads N --optimizer gn
  sextant optimize FILE --json --threads N --error lie     (GTSAM's convention)
  benches/peers/build/ceres_runner FILE --threads N        (LM, "g2o" errors)
  PYTHON benches/peers/gtsam_runner.py FILE                ("lie" errors, single-threaded)
  PYTHON benches/peers/g2o_runner.py FILE --algorithm gn   (and lm; the g2opy wheel)
  benches/peers/build-g2o/g2o_runner FILE --algorithm gn   (and lm; g2o built from source,
                                                           CHOLMOD; --g2o-source-linear-solver)
With --repeat K every command runs K times and the run with the best solve time is kept.
--peers picks the peers (default: all; a runner that is not built is skipped with a note).
"peer / sextant" divides a peer's solve time by sextant's default run in the same error
convention (Ceres and g2o by sextant's default, GTSAM by sextant --error lie). The summary
table has one row per file; "fastest peer / sextant" divides the fastest peer's solve time,
in any convention, by sextant's (default, and --optimizer gn); only peers whose χ² is within
0.1 % of the lowest any run reached in the same convention count (the others are marked †). A missing sextant binary is
skipped with a note.
Files: --datasets names files in $SEXTANT_DATASETS, else ../shared/datasets beside the
repository root (--datasets '' for none); --files adds any other paths (edges-only or
synthetic graphs). A file whose poses do not all have vertices (edges only) is optimised by
sextant as it is (its default start composes the edges along a spanning tree, odometry
first); the peers get the same start: the file with the vertices of
`sextant optimize FILE --max-iterations 0 -o START.g2o` (written once per file, not timed).
"""
import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
DEFAULT_DATASETS = "M3500,intel,city10000,sphere2500,parking-garage,tinyGrid3D"
CHI2_SLACK = 1e-3  # a run within 0.1 % of the lowest χ² of its convention has converged
PEERS = ("ceres", "gtsam", "g2o", "g2o-source")
# Summary columns: (library, run) of each job, in this order.
SUMMARY = [("sextant", "default"), ("sextant", "gn"), ("g2o", "GN wheel"), ("g2o", "LM wheel"),
           ("g2o", "GN source"), ("g2o", "LM source"), ("ceres", "LM"), ("gtsam", "LM")]


def run(cmd, timeout, env):
    """Runs cmd under /usr/bin/time; returns (JSON record or None, peak RSS MB, error text)."""
    proc = subprocess.Popen(["/usr/bin/time", "-f", "%M", *map(str, cmd)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the whole group: time and the runner under it
        proc.communicate()
        return None, None, f"timeout after {timeout} s"
    err_lines = err.strip().splitlines()
    rss_mb = None
    if err_lines and err_lines[-1].isdigit():
        rss_mb = int(err_lines.pop()) / 1024.0
    record = next((json.loads(l) for l in reversed(out.splitlines()) if l.startswith("{")), None)
    if proc.returncode != 0 or record is None:
        own = [l for l in err_lines if not l.startswith("Command ")]  # time's own notes
        tail = "; ".join(own[-3:]).replace("|", "/")
        return record, rss_mb, f"exit {proc.returncode}: {tail or 'no JSON on stdout'}"
    return record, rss_mb, None


def best_of(cmd, repeat, timeout, env):
    """Runs cmd `repeat` times; keeps the run with the smallest solve_seconds."""
    runs = []
    for _ in range(repeat):
        record, rss_mb, error = run(cmd, timeout, env)
        runs.append({"record": record, "peak_rss_mb": rss_mb, "error": error})
        if error:
            break
    ok = [r for r in runs if not r["error"]]
    best = min(ok, key=lambda r: r["record"]["solve_seconds"]) if ok else runs[-1]
    return {"command": " ".join(map(str, cmd)), **best,
            "solve_seconds_all": [r["record"]["solve_seconds"] for r in ok]}


def needs_start(path):
    """Whether some pose of the file has no vertex (an edges-only file, say)."""
    vertices, ends = set(), set()
    with open(path) as f:
        for line in f:
            tok = line.split()
            if not tok:
                continue
            if tok[0] in ("VERTEX_SE2", "VERTEX_SE3:QUAT"):
                vertices.add(tok[1])
            elif tok[0] in ("EDGE_SE2", "EDGE_SE3:QUAT"):
                ends.update(tok[1:3])
    return not ends <= vertices


def fmt(x, spec):
    return "–" if x is None else format(x, spec)


def table(name, rows):
    lines = [f"### {name}", "",
             "| library | run | convention | final χ² | iterations | solve [s] | total [s] | "
             "peak RSS [MB] | peer / sextant |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    sextant_time = {r["convention"]: r["solve"] for r in rows
                    if r["library"] == "sextant" and r["run"] in ("default", "lie") and r["solve"]}
    for r in rows:
        if r.get("error"):
            lines.append(f"| {r['library']} | {r['run']} | {r['convention']} | {r['error']} "
                         "| | | | | |")
            continue
        ratio = None
        if r["library"] != "sextant" and sextant_time.get(r["convention"]):
            ratio = r["solve"] / sextant_time[r["convention"]]
        lines.append(f"| {r['library']} | {r['run']} | {r['convention']} | "
                     f"{fmt(r['chi2'], '.6g')} | {fmt(r['iterations'], 'd')} | "
                     f"{fmt(r['solve'], '.4f')} | {fmt(r['total'], '.4f')} | "
                     f"{fmt(r['rss'], '.1f')} | {fmt(ratio, '.2f')} |")
    return "\n".join(lines)


def summary(per_file):
    """One row per file: each run's solve time (χ², iterations), the fastest peer, the ratios."""
    present = [c for c in SUMMARY if any(c in rows for rows in per_file.values())]
    head = {("sextant", "default"): "sextant default", ("sextant", "gn"): "sextant --optimizer gn",
            ("g2o", "GN wheel"): "g2o GN (wheel)", ("g2o", "LM wheel"): "g2o LM (wheel)",
            ("g2o", "GN source"): "g2o GN (source)", ("g2o", "LM source"): "g2o LM (source)",
            ("ceres", "LM"): "Ceres LM", ("gtsam", "LM"): "GTSAM LM (lie)"}
    lines = ["### Summary: solve [s] (final χ², iterations); † = χ² more than "
             f"{CHI2_SLACK:.1%} above the lowest of its convention (not counted as fastest)", "",
             "| file | " + " | ".join(head[c] for c in present) +
             " | fastest peer | fastest peer / sextant default | fastest peer / sextant gn |",
             "|---|" + "---:|" * (len(present) + 3)]
    for name, rows in per_file.items():
        ok_rows = {c: r for c, r in rows.items()
                   if not r.get("error") and r["solve"] is not None and r["chi2"] is not None}
        best = {}  # lowest χ² per convention, over every run
        for r in ok_rows.values():
            best[r["convention"]] = min(best.get(r["convention"], r["chi2"]), r["chi2"])
        converged = {c for c, r in ok_rows.items()
                     if r["chi2"] <= best[r["convention"]] * (1 + CHI2_SLACK)}
        cells = []
        for c in present:
            r = rows.get(c)
            if r is None:
                cells.append("")
            elif c not in ok_rows:
                cells.append("failed")
            else:
                it = "–" if r["iterations"] is None else r["iterations"]
                mark = "" if c in converged else " †"
                cells.append(f"{r['solve']:.4f} ({fmt(r['chi2'], '.6g')}, {it}){mark}")
        peers = [(r["solve"], f"{head[c]}") for c, r in ok_rows.items()
                 if c[0] != "sextant" and c in converged and r["solve"]]
        fastest = min(peers) if peers else None
        ratios = []
        for c in (("sextant", "default"), ("sextant", "gn")):
            s = rows.get(c)
            ok = fastest and s and not s.get("error") and s["solve"]
            ratios.append(fmt(fastest[0] / s["solve"] if ok else None, ".2f"))
        lines.append(f"| {name} | " + " | ".join(cells) +
                     f" | {fastest[1] if fastest else '–'} | {ratios[0]} | {ratios[1]} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", default=DEFAULT_DATASETS,
                    help="comma-separated names in the datasets folder, .g2o optional ('' for none)")
    ap.add_argument("--files", nargs="+", default=[], metavar="FILE",
                    help="more graphs, by path (edges-only and synthetic ones too)")
    ap.add_argument("--peers", default=",".join(PEERS),
                    help=f"comma-separated, of {','.join(PEERS)} (default: all that are built)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1, help="for sextant and Ceres")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per run")
    ap.add_argument("--max-iterations", type=int, default=100, help="for the peers")
    ap.add_argument("--tolerance", type=float, default=1e-6, help="peers' relative cost decrease")
    ap.add_argument("--sextant", default=str(ROOT / "target/release/sextant"))
    ap.add_argument("--ceres", default=str(HERE / "build/ceres_runner"))
    ap.add_argument("--g2o-source", default=str(HERE / "build-g2o/g2o_runner"),
                    help="the runner built by build_g2o.sh")
    ap.add_argument("--g2o-source-linear-solver", default="cholmod", choices=("cholmod", "eigen"),
                    help="the source-build runner's linear solver")
    ap.add_argument("--python", default=shutil.which("python3") or sys.executable,
                    help="interpreter with gtsam and g2opy (the one install.sh used)")
    ap.add_argument("--json-out", help="write all raw results here")
    args = ap.parse_args()

    peers = [p for p in args.peers.split(",") if p]
    unknown = set(peers) - set(PEERS)
    if unknown:
        ap.error(f"unknown --peers {','.join(sorted(unknown))} (choose from {','.join(PEERS)})")
    data_dir = Path(os.environ.get("SEXTANT_DATASETS", ROOT.parent / "shared/datasets"))
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OMP_THREAD_LIMIT", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(args.threads)
    peer_opts = ["--max-iterations", args.max_iterations]
    notes = []
    have_sextant = Path(args.sextant).exists()
    if not have_sextant:
        notes.append(f"sextant binary {args.sextant} not found: sextant skipped "
                     "(cargo build --release).")
    if "ceres" in peers and not Path(args.ceres).exists():
        notes.append(f"{args.ceres} not found: Ceres skipped (bash benches/peers/build.sh).")
        peers.remove("ceres")
    if "g2o-source" in peers and not Path(args.g2o_source).exists():
        notes.append(f"{args.g2o_source} not found: g2o from source skipped "
                     "(bash benches/peers/build_g2o.sh).")
        peers.remove("g2o-source")

    paths = []
    for name in filter(None, args.datasets.split(",")):
        paths.append(data_dir / (name if name.endswith(".g2o") else name + ".g2o"))
    paths += [Path(f) for f in args.files]

    results, tables, per_file = [], [], {}
    tmp = tempfile.TemporaryDirectory(prefix="sextant_compare_")
    for path in paths:
        if not path.exists():
            notes.append(f"{path} not found: skipped.")
            continue
        label = path.name if path.name not in per_file else str(path)
        start = path  # what the peers load
        if needs_start(path):
            if have_sextant:
                start = Path(tmp.name) / f"{len(per_file)}_{path.stem}.start.g2o"
                cmd = [args.sextant, "optimize", path, "--max-iterations", "0", "--threads",
                       args.threads, "-o", start]
                done = subprocess.run(list(map(str, cmd)), capture_output=True, text=True, env=env)
                if done.returncode != 0:
                    notes.append(f"{label}: the start failed ({done.stderr.strip()[-200:]}); "
                                 "the peers get the file as it is.")
                    start = path
                else:
                    notes.append(f"{label}: not every pose has a vertex; the peers start from "
                                 "sextant's default start (spanning tree, odometry first).")
            else:
                notes.append(f"{label}: not every pose has a vertex and sextant is missing; "
                             "the peers get the file as it is (g2o_runner.py chains it itself).")
        jobs = []  # (library, run, convention, command)
        if have_sextant:
            base = [args.sextant, "optimize", path, "--json", "--threads", args.threads]
            jobs += [("sextant", "default", "g2o", base),
                     ("sextant", "gn", "g2o", [*base, "--optimizer", "gn"]),
                     ("sextant", "lie", "lie", [*base, "--error", "lie"])]
        if "ceres" in peers:
            jobs.append(("ceres", "LM", "g2o", [args.ceres, start, "--threads", args.threads,
                                                *peer_opts, "--function-tolerance",
                                                args.tolerance]))
        if "gtsam" in peers:
            jobs.append(("gtsam", "LM", "lie", [args.python, HERE / "gtsam_runner.py", start,
                                                *peer_opts, "--relative-tolerance",
                                                args.tolerance]))
        for alg in ("gn", "lm"):
            if "g2o" in peers:
                jobs.append(("g2o", f"{alg.upper()} wheel", "g2o",
                             [args.python, HERE / "g2o_runner.py", start, "--algorithm", alg,
                              *peer_opts, "--relative-tolerance", args.tolerance]))
        for alg in ("gn", "lm"):
            if "g2o-source" in peers:
                jobs.append(("g2o", f"{alg.upper()} source", "g2o",
                             [args.g2o_source, start, "--algorithm", alg, *peer_opts,
                              "--relative-tolerance", args.tolerance, "--linear-solver",
                              args.g2o_source_linear_solver]))
        rows = {}
        for library, run_name, conv, cmd in jobs:
            print(f"[{label}] {library} {run_name} ({conv}) ...", file=sys.stderr, flush=True)
            res = best_of(cmd, args.repeat, args.timeout, env)
            rec = res["record"] or {}
            conv = rec.get("error_convention", rec.get("convention", conv))
            results.append({"dataset": label, "library": library, "run": run_name,
                            "convention": conv, **res})
            rows[(library, run_name)] = {
                "library": library, "run": run_name, "convention": conv, "error": res["error"],
                "chi2": rec.get("final_chi2"), "iterations": rec.get("iterations"),
                "solve": rec.get("solve_seconds"), "total": rec.get("total_seconds"),
                "rss": res["peak_rss_mb"]}
        per_file[label] = rows
        tables.append(table(label, list(rows.values())))
    tmp.cleanup()

    if per_file:
        tables.append(summary(per_file))
    print("\n\n".join(tables))
    notes.append(f"threads = {args.threads}; best solve time of {args.repeat} run(s); peak RSS "
                 "by /usr/bin/time (GTSAM's and the g2o wheel's include the Python "
                 "interpreter). total [s] is sextant's total_seconds (reading the file too).")
    print("\n" + "\n".join(f"- {n}" for n in notes))
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
