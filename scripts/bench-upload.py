#!/usr/bin/env python3
"""Upload to scored under load (issue 22): a real server (release build, a
fresh data dir, no default suites, --workers W: 1 by default, as serve's) with one
suite of one M3500-size dataset (m3500_carlone and its truth, from
../shared/datasets or $MAPBENCH_DATASETS), and C clients each uploading N
one-dataset submissions, one after the other (the problem's optimum as
posterior, each archive differing by a comment line): a client uploads,
waits until its submission is done (polling every 20 ms), then uploads the
next, so that C submissions are in the server at once. For each: the time
from the end of its upload to `status: done` on the server's clock (its
`created_at`, stored as the upload is accepted, to its `finished_at`, in
ms), so that the polling's period does not enter the figure (polling
faster would load the server it measures: 8 clients every 2 ms are
thousands of queries a second).
Prints the median, p90, p99 and max over all submissions.
With --code MODULE the suite takes code, and each submission is that WASI
module (each copy with a custom section of its own, so that no two are the
same upload): the time then includes the module's checks, compiles and run.
Standard library only. Usage: scripts/bench-upload.py [--clients 8] [--per-client 25] [--workers 1] [--binary PATH]
[--code MODULE]
"""
import argparse, io, os, subprocess, sys, tempfile, threading, time, urllib.request, zipfile

from benchhttp import get, post_submission  # scripts/benchhttp.py

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MB = os.path.join(ROOT, "target", "release", "mapbench")


def quantile(v, q):
    return v[min(len(v) - 1, round(q * (len(v) - 1)))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--per-client", type=int, default=25)
    ap.add_argument("--workers", type=int, default=1, help="serve --workers (jobs at once in the server)")
    ap.add_argument("--binary", default=MB, help="the mapbench to measure (default: the release build; another one for an A/B)")
    ap.add_argument("--code", help="a WASI module to submit as code (e.g. the reference gauss-newton.wasm)")
    ap.add_argument("--datasets", default=os.environ.get("MAPBENCH_DATASETS",
                                                         os.path.join(ROOT, "..", "shared", "datasets")))
    a = ap.parse_args()
    mb = a.binary
    if not os.path.exists(mb):
        sys.exit(f"no {mb}: build first (cargo build --release)")
    problem = os.path.join(a.datasets, "2d", "m3500_carlone.g2o")
    truth = os.path.join(a.datasets, "2d", "m3500_groundtruth.g2o")
    if not os.path.exists(problem):
        sys.exit(f"no {problem}: set --datasets or $MAPBENCH_DATASETS")
    with tempfile.TemporaryDirectory() as tmp:
        dirs = ["--data-dir", os.path.join(tmp, "data"), "--truth-dir", os.path.join(tmp, "truth")]
        imp = [mb, "dataset", "import", "--suite", "load", "--slug", "m3500", "--problem", problem] + dirs
        if os.path.exists(truth):
            imp += ["--truth", truth]
        subprocess.run(imp, capture_output=True, check=True)
        subprocess.run([mb, "suite", "quota", "load", "--count", "0"] + dirs, capture_output=True, check=True)
        if a.code:
            subprocess.run([mb, "suite", "accept", "load", "code"] + dirs, capture_output=True, check=True)
            module = open(a.code, "rb").read()
        token = subprocess.run([mb, "token", "create", "--name", "bench"] + dirs, capture_output=True, text=True,
                               check=True).stdout.strip()
        posterior = os.path.join(tmp, "m3500.g2o")
        subprocess.run([mb, "solve", "--method", "gn", "--out", posterior, problem], capture_output=True, check=True)
        data = open(posterior, "rb").read()
        p = subprocess.Popen([mb, "serve", "--addr", "127.0.0.1:0", "--no-default-suites", "--rate-limit", "0",
                              "--poll-seconds", "0.05", "--workers", str(a.workers)] + dirs,
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            base = p.stdout.readline().strip().removeprefix("listening on ")

            def archive(i):
                if a.code:
                    # A custom section (id 0): its size, its name's length and name, then nothing.
                    name = f"copy {i}".encode()
                    return module + bytes([0, len(name) + 1, len(name)]) + name
                buf = io.BytesIO()
                with zipfile.ZipFile(buf, "w") as z:
                    z.writestr("m3500.g2o", data + f"# submission {i}\n".encode())
                return buf.getvalue()

            archives = [archive(i) for i in range(a.clients * a.per_client)]
            ids, latencies, errors = [], [], []
            lock = threading.Lock()
            start = threading.Barrier(a.clients)

            def client(c):
                start.wait()
                for k in range(a.per_client):
                    i = c * a.per_client + k
                    try:
                        meta = {"suite": "load", "method": f"m {i}"}
                        if a.code:
                            meta["kind"] = "code"
                        sid = post_submission(base, token, meta, archives[i], "solver.wasm" if a.code else "r.zip")
                        while get(f"{base}/api/v1/submissions/{sid}", token)["status"] not in ("done", "failed"):
                            time.sleep(0.02)
                        with lock:
                            ids.append(sid)
                    except Exception as e:  # noqa: BLE001 (a failed request is reported, not fatal)
                        with lock:
                            errors.append(repr(e))

            threads = [threading.Thread(target=client, args=(c,)) for c in range(a.clients)]
            t0 = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            for sid in ids:
                while (v := get(f"{base}/api/v1/submissions/{sid}", token))["status"] not in ("done", "failed"):
                    time.sleep(0.05)
                if v["status"] != "done" or v.get("error"):
                    errors.append(f"submission {sid}: {v['status']} {v.get('error')}")
                latencies.append((v["finished_at"] - v["created_at"]) / 1e3)
            wall = time.perf_counter() - t0
        finally:
            p.terminate()
            p.wait()
    latencies.sort()
    n = len(latencies)
    print(f"{a.clients} clients x {a.per_client} submissions: {n} scored, {len(errors)} errors, {wall:.2f} s wall")
    if n:
        ms = lambda v: f"{v * 1e3:.1f} ms"
        print(f"upload end to done: median {ms(quantile(latencies, 0.5))}, p90 {ms(quantile(latencies, 0.9))}, "
              f"p99 {ms(quantile(latencies, 0.99))}, max {ms(latencies[-1])}")
    for e in errors[:5]:
        print("error:", e)


if __name__ == "__main__":
    main()
