#!/usr/bin/env bash
# Builds the Fast DDS probe (probe.cpp) as $1 against the Fast DDS installed under $2: Debian's
# libfastrtps-dev when $2 is /usr, or a ROS wheel's (its venv: include/, lib/). Rebuilds only when
# the source or this script is newer than the binary.
#   build.sh target/fastdds/probe-2.9 /usr
#   build.sh target/fastdds/probe-2.14 .venv-jazzy
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="$1"
prefix="$(cd "${2:-/usr}" && pwd)"
if [ -x "$out" ] && [ "$out" -nt "$here/probe.cpp" ] && [ "$out" -nt "$here/build.sh" ]; then
    exit 0
fi
mkdir -p "$(dirname "$out")"
# Fast DDS 3 is libfastdds; 2.x is libfastrtps.
if compgen -G "$prefix/lib/libfastdds.so*" >/dev/null; then
    library=-lfastdds
else
    library=-lfastrtps
fi
flags=()
if [ "$prefix" != /usr ]; then
    # The wheel's libraries, found at run time without LD_LIBRARY_PATH; the OpenSSL and tinyxml2
    # they need (auditwheel's hashed copies) sit in the Fast DDS package's `.libs` folder.
    # DT_RPATH, not RUNPATH: it also serves the libraries libfast* loads in turn.
    flags=(-I"$prefix/include" -L"$prefix/lib" -Wl,--disable-new-dtags -Wl,-rpath,"$prefix/lib")
    for vendored in "$prefix"/lib/python3*/site-packages/ros_fast{dds,rtps}.libs; do
        [ -d "$vendored" ] && flags+=(-Wl,-rpath,"$vendored" -Wl,-rpath-link,"$vendored")
    done
fi
g++ -O2 -std=c++17 "${flags[@]}" -o "$out.tmp" "$here/probe.cpp" "$library" -lfastcdr -lpthread
mv "$out.tmp" "$out"
