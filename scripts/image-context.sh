#!/bin/sh
# The folder an image is made of (Dockerfile.runtime): the binary, the
# stylesheet, and the empty volume folders. Usage: image-context.sh BINARY DIR
#
# A static binary (x86_64-unknown-linux-musl: what hosts build) is all the
# image needs. A dynamically linked one (the tests' own build, which is what
# CI puts in the image: a second build of every dependency for the musl
# target would double CI's time) takes its loader and the libraries ldd
# lists along, at the paths it looks for them, since FROM scratch has no libc.
set -eu
binary=$1
dir=$2
here=$(dirname "$0")/..
rm -rf "$dir"
mkdir -p "$dir/data" "$dir/truth" "$dir/static"
# Without its debug info the binary is a quarter of the size.
strip -o "$dir/mapbench" "$binary" 2>/dev/null || cp "$binary" "$dir/mapbench"
if ldd "$binary" >/dev/null 2>&1; then
    # Lines like "libc.so.6 => /lib/x86_64-linux-gnu/libc.so.6 (0x...)" and "/lib64/ld-linux-x86-64.so.2 (0x...)".
    for lib in $(ldd "$binary" | sed -n 's/.*=> \(\/[^ ]*\) .*/\1/p; s/^[[:space:]]*\(\/[^ ]*\) .*/\1/p'); do
        mkdir -p "$dir$(dirname "$lib")"
        cp -L "$lib" "$dir$lib"
    done
    echo "$binary is dynamically linked: its loader and libraries are in the image too" >&2
fi
cp -r "$here/static/." "$dir/static/"
cp "$here/Dockerfile.runtime" "$dir/Dockerfile"
