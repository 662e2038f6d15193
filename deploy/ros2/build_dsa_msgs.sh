#!/usr/bin/env bash
# Build deploy/ros2/dsa_msgs against the ROS 2 Kilted wheels of the active virtual environment
# (pip install '.[ros]'), without colcon, and install it into PREFIX (default build/dsa_msgs).
# Then `eval "$(deploy/ros2/build_dsa_msgs.sh --env PREFIX)"` sets what rclpy needs.
# On a robot with ROS 2 from apt use colcon instead (docs/dots.md, "From a fresh DOTS robot to a running swarm").
#
# The build (rosidl's generators, CMake, about 80 s of CPU) is cached: an install made from the
# same inputs (every file of dsa_msgs, this script, wheels.cmake, the Python version, the
# versions of the ros_* wheels, cmake's version) is copied instead of rebuilt. Nothing but
# rosidl's output is cached, so what the tests compare against (the RIHS01 hashes in
# share/dsa_msgs/msg/*.json, the generated classes) is still rosidl's for exactly these .msg
# files. Cache directory: DSA_MSGS_CACHE, default ${XDG_CACHE_HOME:-~/.cache}/dsa-swarm/dsa_msgs;
# DSA_MSGS_CACHE=off always builds.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
VENV="$(python -c 'import sys; print(sys.prefix)')"
PYVER="$(python -c 'import sys; print(f"python{sys.version_info[0]}.{sys.version_info[1]}")')"

env_lines() {
    local prefix="$1"
    echo "export AMENT_PREFIX_PATH=\"$prefix:$VENV\""
    echo "export LD_LIBRARY_PATH=\"$prefix/lib:$VENV/lib\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}\""
    echo "export PYTHONPATH=\"$prefix/lib/$PYVER/site-packages:$ROOT/deploy/ros2/dsa_dots\${PYTHONPATH:+:\$PYTHONPATH}\""
    echo "export DSA_MSGS_PREFIX=\"$prefix\""
}

if [ "${1:-}" = "--env" ]; then
    env_lines "$(realpath -m "${2:-$ROOT/build/dsa_msgs}")"
    exit 0
fi
PREFIX="$(realpath -m "${1:-$ROOT/build/dsa_msgs}")"

cache_key() {
    local site
    site="$(python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
    {
        (cd "$HERE" && find dsa_msgs -type f -print0 | LC_ALL=C sort -z | xargs -0 sha256sum)
        (cd "$HERE" && sha256sum build_dsa_msgs.sh wheels.cmake)
        echo "$PYVER"
        find "$site" -maxdepth 1 -name 'ros_*.dist-info' -printf '%f\n' | LC_ALL=C sort
        cmake --version | head -n 1
    } | sha256sum | cut -c1-20
}

CACHE="${DSA_MSGS_CACHE-${XDG_CACHE_HOME:-$HOME/.cache}/dsa-swarm/dsa_msgs}"
[ "$CACHE" = "off" ] && CACHE=""
if [ -n "$CACHE" ]; then
    KEY="$(cache_key)"
    if [ -f "$CACHE/$KEY/share/dsa_msgs/package.xml" ]; then
        mkdir -p "$PREFIX" && cp -a "$CACHE/$KEY/." "$PREFIX/"
        echo "dsa_msgs installed in $PREFIX (cached build $KEY)" >&2
        exit 0
    fi
fi

BUILD="$(mktemp -d)"
trap 'rm -rf "$BUILD"' EXIT
export AMENT_PREFIX_PATH="$VENV"
cmake -S "$HERE/dsa_msgs" -B "$BUILD" -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$PREFIX" \
    -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
    -DCMAKE_PROJECT_INCLUDE="$HERE/wheels.cmake" > "$BUILD/configure.log" 2>&1 \
    || { tail -30 "$BUILD/configure.log" >&2; echo "dsa_msgs: cmake configure failed" >&2; exit 1; }
cmake --build "$BUILD" -j "$(nproc)" > "$BUILD/build.log" 2>&1 \
    || { grep -m 20 -i -A3 error "$BUILD/build.log" >&2; echo "dsa_msgs: build failed" >&2; exit 1; }
cmake --install "$BUILD" > /dev/null
echo "dsa_msgs built and installed in $PREFIX" >&2
if [ -n "$CACHE" ]; then
    # atomically: a half-written entry is never taken for a build
    mkdir -p "$CACHE"
    TMPC="$(mktemp -d "$CACHE/.$KEY.XXXXXX")"
    cp -a "$PREFIX/." "$TMPC/"
    if mv -T "$TMPC" "$CACHE/$KEY" 2>/dev/null; then
        echo "dsa_msgs cached as $CACHE/$KEY" >&2
    else
        rm -rf "$TMPC"  # another build stored the same key first
    fi
fi
