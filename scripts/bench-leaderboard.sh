#!/usr/bin/env bash
# The leaderboard page under load, beside nginx serving the same page saved
# as a static file, in one run (BENCHMARKS.md section 6).
#
# usage: scripts/bench-leaderboard.sh [seconds per run, default 10] [connections, default 16]
# needs: nginx, oha (cargo install oha), a release build (cargo build --release).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-10}
conns=${2:-16}
bin=${MAPBENCH_BIN:-target/release/mapbench}
[ -x "$bin" ] || { echo "build first: cargo build --release" >&2; exit 2; }
command -v nginx >/dev/null || { echo "needs nginx (apt-get install nginx)" >&2; exit 2; }
command -v oha >/dev/null || { echo "needs oha (cargo install oha)" >&2; exit 2; }

work=$(mktemp -d)
chmod 755 "$work"   # nginx workers run as another user
trap 'kill $(jobs -p) 2>/dev/null; [ -f "$work/nginx.pid" ] && kill "$(cat "$work/nginx.pid")" 2>/dev/null; rm -rf "$work"' EXIT

# mapbench on a fresh data dir with the default suites, without a rate limit.
"$bin" serve --addr 127.0.0.1:0 --data-dir "$work/data" --truth-dir "$work/truth" --rate-limit 0 \
    > "$work/serve.out" 2> "$work/serve.log" &
for _ in $(seq 100); do grep -q "listening on" "$work/serve.out" && break; sleep 0.1; done
base=$(sed -n 's/^listening on //p' "$work/serve.out")
page=/suites/manhattan-2d
# Wait until the default suites are prepared (their baselines are on the page).
for _ in $(seq 600); do
    curl -s "$base/api/v1/suites/manhattan-2d/leaderboard" | grep -q '"baseline":true' && break
    sleep 0.5
done
sleep 2

# nginx serving the page as mapbench renders it now.
mkdir -p "$work/www" && chmod 755 "$work/www"
curl -s "$base$page" > "$work/www/index.html"
# Both serve the page gzip-compressed to a client that asks (as oha does by
# default) and plain otherwise: nginx from a compressed copy made once
# (gzip_static), as mapbench keeps its page compressed once per revision.
gzip -k -6 "$work/www/index.html"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
cat > "$work/nginx.conf" <<EOF
worker_processes auto;
pid $work/nginx.pid;
error_log $work/nginx-error.log;
events { worker_connections 1024; }
http {
    access_log off;
    client_body_temp_path $work/tmp;
    proxy_temp_path $work/tmp;
    fastcgi_temp_path $work/tmp;
    uwsgi_temp_path $work/tmp;
    scgi_temp_path $work/tmp;
    server {
        listen 127.0.0.1:$port;
        root $work/www;
        location / { default_type text/html; gzip_static on; gzip_vary on; try_files /index.html =404; }
    }
}
EOF
mkdir -p "$work/tmp"
nginx -c "$work/nginx.conf"
sleep 0.5

run() { # name url [oha flags]
    oha -z "${seconds}s" -c "$conns" --no-tui --output-format json "${@:3}" "$2" > "$work/$1.json"
    python3 - "$1" "$work/$1.json" <<'PY'
import json, sys
name, path = sys.argv[1], sys.argv[2]
r = json.load(open(path))
s, p = r["summary"], r["latencyPercentiles"]
codes = r.get("statusCodeDistribution", {})
print(f"{name:15s} {s['requestsPerSec']:10.0f} req/s   p50 {p['p50'] * 1000:6.2f} ms   p99 {p['p99'] * 1000:6.2f} ms   status {codes}")
PY
}
echo "page: $page ($(wc -c < "$work/www/index.html") bytes, $(wc -c < "$work/www/index.html.gz") gzip-compressed), $conns connections, $seconds s each"
ratio() {
    python3 - "$work/nginx$1.json" "$work/mapbench$1.json" "$2" <<'PY'
import json, sys
n, m = (json.load(open(p))["summary"]["requestsPerSec"] for p in sys.argv[1:3])
print(f"mapbench / nginx ({sys.argv[3]}): {m / n:.2f} of nginx's requests per second")
PY
}
# Compressed (what browsers ask for), then plain.
run nginx "http://127.0.0.1:$port/"
run mapbench "$base$page"
ratio "" "gzip"
run nginx-plain "http://127.0.0.1:$port/" --disable-compression
run mapbench-plain "$base$page" --disable-compression
ratio "-plain" "plain"
