#!/bin/sh
# The folder an image is made of (Dockerfile.runtime): the static binary, the
# stylesheet, and the empty volume folders. Usage: image-context.sh BINARY DIR
set -eu
binary=$1
dir=$2
here=$(dirname "$0")/..
# FROM scratch has no libc: a dynamically linked binary would not start.
if command -v file >/dev/null 2>&1 && ! file -L "$binary" | grep -Eq "statically linked|static-pie linked"; then
    echo "$binary is not statically linked: build it with --target x86_64-unknown-linux-musl" >&2
    exit 2
fi
rm -rf "$dir"
mkdir -p "$dir/data" "$dir/truth" "$dir/static"
# Without its debug info the binary is a quarter of the size.
strip -o "$dir/mapbench" "$binary" 2>/dev/null || cp "$binary" "$dir/mapbench"
cp -r "$here/static/." "$dir/static/"
cp "$here/Dockerfile.runtime" "$dir/Dockerfile"
