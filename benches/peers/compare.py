#!/usr/bin/env python3
"""Side-by-side pose-graph benchmark: sextant vs Ceres vs GTSAM, one markdown table per dataset.

    bash benches/peers/install.sh && bash benches/peers/build.sh   # once
    cargo build --release                                          # the sextant binary
    python3 benches/peers/compare.py [--datasets M3500,sphere2500] [--repeat 3]
        [--threads 1] [--json-out results.json] [--sextant target/release/sextant]

For each dataset it runs, one after another, each under `/usr/bin/time -f %M` (peak RSS
in KB, the last line of stderr) and a timeout:
  sextant optimize FILE --json --threads N --error g2o    (and --error lie)
  benches/peers/build/ceres_runner FILE --threads N       ("g2o" errors)
  PYTHON benches/peers/gtsam_runner.py FILE               ("lie" errors, single-threaded)
With --repeat K every command runs K times and the run with the best solve time is kept.
"peer / sextant" divides a peer's solve time by sextant's in the same error convention
(Ceres by sextant-g2o, GTSAM by sextant-lie). A missing sextant binary is skipped with a note.
Datasets come from $SEXTANT_DATASETS, else ../shared/datasets beside the repository root.
"""
import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
DEFAULT_DATASETS = "M3500,intel,city10000,sphere2500,parking-garage,tinyGrid3D"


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


def fmt(x, spec):
    return "–" if x is None else format(x, spec)


def table(name, rows):
    lines = [f"### {name}", "",
             "| library | convention | final χ² | iterations | solve [s] | peak RSS [MB] | peer / sextant |",
             "|---|---|---:|---:|---:|---:|---:|"]
    sextant_time = {r["convention"]: r["solve"] for r in rows if r["library"] == "sextant" and r["solve"]}
    for r in rows:
        if r.get("error"):
            lines.append(f"| {r['library']} | {r['convention']} | {r['error']} | | | | |")
            continue
        ratio = None
        if r["library"] != "sextant" and sextant_time.get(r["convention"]):
            ratio = r["solve"] / sextant_time[r["convention"]]
        lines.append(f"| {r['library']} | {r['convention']} | {fmt(r['chi2'], '.6g')} | "
                     f"{fmt(r['iterations'], 'd')} | {fmt(r['solve'], '.4f')} | "
                     f"{fmt(r['rss'], '.1f')} | {fmt(ratio, '.2f')} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", default=DEFAULT_DATASETS, help="comma-separated, .g2o optional")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1, help="for sextant and Ceres")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per run")
    ap.add_argument("--max-iterations", type=int, default=100, help="for the peers")
    ap.add_argument("--tolerance", type=float, default=1e-6, help="peers' relative cost decrease")
    ap.add_argument("--sextant", default=str(ROOT / "target/release/sextant"))
    ap.add_argument("--ceres", default=str(HERE / "build/ceres_runner"))
    ap.add_argument("--python", default=shutil.which("python3") or sys.executable,
                    help="interpreter with gtsam (the one install.sh used)")
    ap.add_argument("--json-out", help="write all raw results here")
    args = ap.parse_args()

    data_dir = Path(os.environ.get("SEXTANT_DATASETS", ROOT.parent / "shared/datasets"))
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OMP_THREAD_LIMIT", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(args.threads)
    peer_opts = ["--max-iterations", args.max_iterations]
    notes = []
    if not Path(args.sextant).exists():
        notes.append(f"sextant binary {args.sextant} not found: sextant skipped "
                     "(cargo build --release).")
    if not Path(args.ceres).exists():
        notes.append(f"{args.ceres} not found: Ceres skipped (bash benches/peers/build.sh).")

    results, tables = [], []
    for name in args.datasets.split(","):
        path = data_dir / (name if name.endswith(".g2o") else name + ".g2o")
        if not path.exists():
            notes.append(f"{path} not found: skipped.")
            continue
        jobs = []
        if Path(args.sextant).exists():
            for conv in ("g2o", "lie"):
                jobs.append(("sextant", conv, [args.sextant, "optimize", path, "--json",
                                               "--threads", args.threads, "--error", conv]))
        if Path(args.ceres).exists():
            jobs.append(("ceres", "g2o", [args.ceres, path, "--threads", args.threads, *peer_opts,
                                          "--function-tolerance", args.tolerance]))
        jobs.append(("gtsam", "lie", [args.python, HERE / "gtsam_runner.py", path, *peer_opts,
                                      "--relative-tolerance", args.tolerance]))
        rows = []
        for library, conv, cmd in jobs:
            print(f"[{path.name}] {library} ({conv}) ...", file=sys.stderr, flush=True)
            res = best_of(cmd, args.repeat, args.timeout, env)
            rec = res["record"] or {}
            conv = rec.get("error_convention", rec.get("convention", conv))
            results.append({"dataset": path.name, "library": library, "convention": conv, **res})
            rows.append({"library": library, "convention": conv, "error": res["error"],
                         "chi2": rec.get("final_chi2"), "iterations": rec.get("iterations"),
                         "solve": rec.get("solve_seconds"), "rss": res["peak_rss_mb"]})
        tables.append(table(path.name, rows))

    print("\n\n".join(tables))
    notes.append(f"threads = {args.threads}; best solve time of {args.repeat} run(s); peak RSS "
                 "by /usr/bin/time (GTSAM's includes the Python interpreter and numpy).")
    print("\n" + "\n".join(f"- {n}" for n in notes))
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
