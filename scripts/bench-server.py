#!/usr/bin/env python3
"""Times the server as a host sees it (release build, a fresh data dir):
1. first start: until the first page (the home page's HTML), until the
   first answer of the API (the suites' list), until every
   default dataset is ready but those of the suites generated in the
   background (robustness-2d) and of the online suite (online-2d), until the
   online suite's are (their three online references run in the sandbox),
   and until the background suite's are all there and ready
   (--robustness-per-level, 100 by default as on a host);
2. submissions: N uploads of Levenberg-Marquardt posteriors for manhattan-2d,
   from the first POST to the last one scored.
Standard library only. Usage: scripts/bench-server.py [--runs 3] [--submissions 20]
[--binary PATH] [--ready-only]. --ready-only stops each run once the default
suites but the background and online ones are ready (the first start's
figure, for A/B runs of two builds: give them in turn with --binary).
"""
import argparse, io, os, subprocess, sys, tempfile, time, urllib.request, zipfile

from benchhttp import get, post_submission  # scripts/benchhttp.py

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MB = os.path.join(ROOT, "target", "release", "mapbench")


def one_run(mb, n_submissions, per_level, ready_only=False):
    with tempfile.TemporaryDirectory() as tmp:
        dirs = ["--data-dir", os.path.join(tmp, "data"), "--truth-dir", os.path.join(tmp, "truth")]
        t0 = time.perf_counter()
        p = subprocess.Popen([mb, "serve", "--addr", "127.0.0.1:0", "--poll-seconds", "0.05", "--rate-limit", "0",
                              "--robustness-per-level", str(per_level)] + dirs,
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            base = p.stdout.readline().strip().removeprefix("listening on ")
            # The first page a visitor would see: the home page, rendered while the suites prepare.
            while True:
                try:
                    with urllib.request.urlopen(base + "/") as r:
                        if r.status == 200 and b"<html" in r.read():
                            break
                except OSError:
                    pass
                time.sleep(0.01)
            first_page = time.perf_counter() - t0
            first = ready = online_ready = None
            while True:
                try:
                    suites = get(base + "/api/v1/suites")["suites"]
                except OSError:
                    time.sleep(0.01)
                    continue
                now = time.perf_counter() - t0
                first = first if first is not None else now
                planned = [s for s in suites if "progress" in s]
                online = [s for s in suites if s.get("online")]
                others = [s for s in suites if "progress" not in s and not s.get("online")]
                if ready is None and others and all(d["ready"] for s in others for d in s["datasets"]):
                    ready = now
                if online_ready is None and online and all(d["ready"] for s in online for d in s["datasets"]):
                    online_ready = now
                if ready is not None and ready_only:
                    return first_page, first, ready, None, None, None, None
                if (ready is not None and online_ready is not None
                        and all(s["progress"]["ready"] == s["progress"]["planned"] for s in planned)):
                    break
                time.sleep(0.05)
            complete = time.perf_counter() - t0
            token = subprocess.run([mb, "token", "create", "--name", "bench"] + dirs, capture_output=True,
                                   text=True, check=True).stdout.strip()
            # N submissions from one account: lift the hidden-truth suite's quota (3 per 72 h).
            subprocess.run([mb, "suite", "quota", "manhattan-2d", "--count", "0"] + dirs, capture_output=True, check=True)
            posteriors = []
            for d in ("manhattan-small", "manhattan-medium", "manhattan-large"):
                prob = os.path.join(tmp, d + ".problem.g2o")
                urllib.request.urlretrieve(f"{base}/api/v1/datasets/{d}/problem", prob)
                out = os.path.join(tmp, d + ".g2o")
                subprocess.run([mb, "solve", "--method", "lm", "--out", out, prob], capture_output=True, check=True)
                posteriors.append((d + ".g2o", open(out, "rb").read()))

            def archive(i):
                # Each upload differs by a comment line: the server refuses one already submitted (409).
                buf = io.BytesIO()
                with zipfile.ZipFile(buf, "w") as z:
                    for k, (name, data) in enumerate(posteriors):
                        z.writestr(name, data + (f"# submission {i}\n".encode() if k == 0 else b""))
                return buf.getvalue()

            archives = [archive(i) for i in range(n_submissions)]
            t1 = time.perf_counter()
            ids = [post_submission(base, token, {"suite": "manhattan-2d", "method": f"lm {i}"}, archives[i])
                   for i in range(n_submissions)]
            accepted = time.perf_counter() - t1
            for i in ids:
                while get(f"{base}/api/v1/submissions/{i}", token)["status"] not in ("done", "failed"):
                    time.sleep(0.02)
            scored = time.perf_counter() - t1
            return first_page, first, ready, online_ready, complete, accepted / n_submissions, scored / n_submissions
        finally:
            p.terminate()
            p.wait()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--submissions", type=int, default=20)
    ap.add_argument("--robustness-per-level", type=int, default=100)
    ap.add_argument("--binary", default=MB, help="the mapbench binary to time (default: the release build)")
    ap.add_argument("--ready-only", action="store_true",
                    help="stop each run when the default suites but robustness-2d and online-2d are ready")
    a = ap.parse_args()
    if not os.path.exists(a.binary):
        sys.exit("build first: cargo build --release")
    rows = [one_run(a.binary, a.submissions, a.robustness_per_level, a.ready_only) for _ in range(a.runs)]
    for name, k in (("first page, the home page (s)", 0), ("first answer of the API (s)", 1),
                    ("default suites ready but robustness, online (s)", 2),
                    ("online-2d ready (s)", 3), ("robustness-2d generated and ready (s)", 4),
                    ("upload accepted, per submission (s)", 5), ("upload to scored, per submission (s)", 6)):
        v = sorted(r[k] for r in rows if r[k] is not None)
        if not v:
            continue
        print(f"{name:42s} min {v[0]:.3f}  median {v[len(v) // 2]:.3f}  max {v[-1]:.3f}")


if __name__ == "__main__":
    main()
