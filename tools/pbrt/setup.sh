#!/usr/bin/env bash
# Build pbrt-v4 (CPU only, Release, target pbrt_exe) from source with its submodules.
#
#   tools/pbrt/setup.sh [--no-apt] [--github]
#
# Result: tools/pbrt/build/bin/pbrt (PREFIX, git-ignored; override with PBRT_PREFIX).
# Sources come from local bare git mirrors (this machine has no GitHub access), one per
# repository, under PBRT_MIRRORS (default /work/.mirror, layout OWNER+NAME/repo). With
# --github (or PBRT_FROM_GITHUB=1) every repository is cloned from https://github.com instead.
#
# Sources and the commits pinned by pbrt-v4 (`git ls-tree HEAD src/ext` at the pbrt commit):
#   pbrt-v4            https://github.com/mmp/pbrt-v4                          5f7a606806a4ac7b939131ded9d7a30ebd02416e
#   double-conversion  https://github.com/google/double-conversion             101e1ba89dc41ceb75090831da97c43a76cd2906
#                      (.gitmodules says mmp/double-conversion; the pin exists in google's repository)
#   filesystem         https://github.com/wjakob/filesystem                    c5f9de30142453eb3c6fe991e82dfc2583373116
#   glfw               https://github.com/glfw/glfw                            7b6aead9fb88b3623e3b3725ebb42670cbe4c579
#   libdeflate         https://github.com/mmp/libdeflate                       1fd0bea6ca2073c68493632dafc4b1ddda1bcbc3
#   lodepng            https://github.com/lvandeve/lodepng                     8c6a9e30576f07bf470ad6f09458a2dcd7a6a84a
#   openexr            https://github.com/AcademySoftwareFoundation/openexr    f723c3940fff287c0a26b425b90a8e764823bfd4
#                      (checked out for pbrt's submodule check; Debian's OpenEXR 3.1 is what is linked)
#   openvdb (NanoVDB)  https://github.com/AcademySoftwareFoundation/openvdb    414bed84c2fc22e188eac7b611aa85c7edd7a5a9
#   ptex               https://github.com/wdas/ptex                            054047d02b9e06e690420b407114d2872435b953
#   qoi                https://github.com/phoboslab/qoi                        028c75fd26e5e0758c7c711216c00404994c1ad3
#   stb                https://github.com/nothings/stb                         af1a5bc352164740c1cc1354942b1c6b72eacb8a
#   utf8proc           https://github.com/JuliaStrings/utf8proc                d7bf128df773c2a1a7242eb80e51e91a769fc985
#   zlib               https://github.com/madler/zlib                          5a82f71ed1dfc0bec044d9702463dbdf84ea3b71
#                      (Debian's zlib1g-dev is what is linked; when the pin is missing from the
#                      mirror the newest mirrored commit is checked out and pbrt's check of that
#                      one submodule's hash is disabled: the directory is then unused)
#
# Snapshot gaps seen with the /work/.mirror copies (December 2026) and how they are handled:
# double-conversion lacks three test sources (its tests are not built: BUILD_TESTING=OFF),
# openexr lacks dwaLookups.h (unused: the system OpenEXR is linked), and
# two generated data files of pbrt (src/pbrt/util/bluenoise.cpp, pmj02tables.cpp, several MB)
# can be absent from a repository snapshot. Then this script writes zero-filled tables with
# the same declarations: only the `pmj02bn` sampler and 8-bit image dithering read them (the
# default `zsobol` sampler and EXR output do not), and tools/pbrt/brume2pbrt.py always writes
# `Sampler "zsobol"`. A build from GitHub has the real files.
#
# Build dependencies (Debian 12): cmake, g++, libopenexr-dev, libimath-dev, zlib1g-dev and the
# X11/GL headers glfw's CMake wants (libx11-dev libxrandr-dev libxinerama-dev libxcursor-dev
# libxi-dev libgl-dev), plus libnanovdb-tools (`nanovdb_convert`, unused by the exporter but
# handy for checking its .nvdb files). Installed with apt-get unless --no-apt.
# The build runs under `nice -n 19` (about 11 minutes of 2 cores).
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
PREFIX="${PBRT_PREFIX:-$HERE/build}"
MIRRORS="${PBRT_MIRRORS:-/work/.mirror}"
FROM_GITHUB="${PBRT_FROM_GITHUB:-0}"
APT=1
JOBS="${PBRT_JOBS:-$(nproc)}"
for a in "$@"; do
    case "$a" in
        --no-apt) APT=0 ;;
        --github) FROM_GITHUB=1 ;;
        -h|--help) sed -n 2,45p "$0"; exit 0 ;;
        *) echo "setup.sh: unknown argument '$a' (expected --no-apt or --github)" >&2; exit 2 ;;
    esac
done

PBRT_COMMIT=5f7a606806a4ac7b939131ded9d7a30ebd02416e
# path-under-src/ext  owner/name  commit
SUBMODULES="
double-conversion google/double-conversion 101e1ba89dc41ceb75090831da97c43a76cd2906
filesystem wjakob/filesystem c5f9de30142453eb3c6fe991e82dfc2583373116
glfw glfw/glfw 7b6aead9fb88b3623e3b3725ebb42670cbe4c579
libdeflate mmp/libdeflate 1fd0bea6ca2073c68493632dafc4b1ddda1bcbc3
lodepng lvandeve/lodepng 8c6a9e30576f07bf470ad6f09458a2dcd7a6a84a
openexr AcademySoftwareFoundation/openexr f723c3940fff287c0a26b425b90a8e764823bfd4
openvdb AcademySoftwareFoundation/openvdb 414bed84c2fc22e188eac7b611aa85c7edd7a5a9
ptex wdas/ptex 054047d02b9e06e690420b407114d2872435b953
qoi phoboslab/qoi 028c75fd26e5e0758c7c711216c00404994c1ad3
stb nothings/stb af1a5bc352164740c1cc1354942b1c6b72eacb8a
utf8proc JuliaStrings/utf8proc d7bf128df773c2a1a7242eb80e51e91a769fc985
zlib madler/zlib 5a82f71ed1dfc0bec044d9702463dbdf84ea3b71
"

die() { echo "setup.sh: $*" >&2; exit 1; }

source_of() { # owner/name -> clone URL or local git dir
    local repo="$1"
    if [ "$FROM_GITHUB" = 1 ]; then
        echo "https://github.com/$repo.git"
    else
        local d="$MIRRORS/${repo%%/*}+${repo##*/}/repo"
        [ -d "$d" ] || die "no mirror of $repo at $d (set PBRT_MIRRORS, or use --github on a machine with network)"
        echo "$d"
    fi
}

# checkout DIR owner/name COMMIT [optional]: a git repository at COMMIT in DIR.
# Returns 1 when COMMIT is absent and the checkout is optional (the newest commit is used).
checkout() {
    local dir="$1" repo="$2" commit="$3" optional="${4:-}"
    local src; src="$(source_of "$repo")"
    if [ -d "$dir/.git" ] && [ "$(git -C "$dir" rev-parse HEAD 2>/dev/null)" = "$commit" ]; then
        return 0
    fi
    if [ -n "$optional" ] && [ -d "$dir/.git" ] && ! git -C "$dir" cat-file -e "$commit^{commit}" 2>/dev/null; then
        return 1  # an earlier run already fell back to the newest commit
    fi
    rm -rf "$dir"
    if [ "$FROM_GITHUB" = 1 ]; then
        git clone --quiet --no-checkout "$src" "$dir"
    else
        git clone --quiet --shared --no-checkout "$src" "$dir"
    fi
    if git -C "$dir" cat-file -e "$commit^{commit}" 2>/dev/null; then
        # A snapshot may lack some large blobs (git then names them on stderr and leaves
        # those files out); the ones the build needs are dealt with below.
        git -C "$dir" -c advice.detachedHead=false checkout --quiet "$commit" 2>"$dir.missing" || true
        if grep -q 'unable to read' "$dir.missing"; then
            echo "setup.sh: $repo: files absent from the snapshot:" \
                "$(grep -o "file of [^ ]*" "$dir.missing" | cut -d' ' -f3 | tr '\n' ' ')" >&2
        fi
        rm -f "$dir.missing"
        return 0
    fi
    [ -n "$optional" ] || die "$repo: pinned commit $commit is not in $src"
    echo "setup.sh: $repo: pinned commit $commit missing from $src; using its newest commit (unused: the system library is linked)" >&2
    git -C "$dir" -c advice.detachedHead=false checkout --quiet "$(git -C "$dir" rev-parse HEAD)"
    return 1
}

if [ "$APT" = 1 ]; then
    echo "== apt-get install build dependencies"
    SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
    $SUDO apt-get install -y --no-install-recommends cmake g++ make git libopenexr-dev libimath-dev \
        zlib1g-dev libx11-dev libxrandr-dev libxinerama-dev libxcursor-dev libxi-dev libgl-dev \
        libnanovdb-tools >/dev/null || die "apt-get install failed (run with --no-apt if the packages are present)"
fi
for tool in cmake g++ make git; do
    command -v "$tool" >/dev/null || die "'$tool' not found (install it or drop --no-apt)"
done

SRC="$PREFIX/src/pbrt-v4"
BUILD="$PREFIX/cmake"
mkdir -p "$PREFIX"
echo "== pbrt-v4 $PBRT_COMMIT into $SRC"
checkout "$SRC" mmp/pbrt-v4 "$PBRT_COMMIT"

echo "$SUBMODULES" | while read -r path repo commit; do
    [ -n "$path" ] || continue
    echo "== src/ext/$path: $repo $commit"
    if ! checkout "$SRC/src/ext/$path" "$repo" "$commit" optional; then
        [ "$path" = zlib ] || die "$repo: pinned commit $commit missing"
        # pbrt links Debian's zlib (find_package(ZLIB) succeeds): skip the check of this pin.
        sed -i 's|^check_ext ("zlib"|# brume setup.sh: zlib pin unavailable, system zlib linked\n# check_ext ("zlib"|' "$SRC/CMakeLists.txt"
    fi
done

for gen in bluenoise pmj02tables; do
    f="$SRC/src/pbrt/util/$gen.cpp"
    if [ ! -s "$f" ]; then
        echo "== $f absent from the snapshot: writing zero-filled tables (pmj02bn sampler unusable)"
        if [ "$gen" = bluenoise ]; then
            cat >"$f" <<'EOF'
// Written by Brume's tools/pbrt/setup.sh: the generated table was absent from the snapshot.
// Zero-filled: BlueNoise() returns 0 (no 8-bit dithering; pmj02bn sampler unusable).
#include <pbrt/util/bluenoise.h>
namespace pbrt {
PBRT_CONST uint16_t
    BlueNoiseTextures[NumBlueNoiseTextures][BlueNoiseResolution][BlueNoiseResolution] = {};
}  // namespace pbrt
EOF
        else
            cat >"$f" <<'EOF'
// Written by Brume's tools/pbrt/setup.sh: the generated table was absent from the snapshot.
// Zero-filled: the pmj02bn sampler is unusable (the default zsobol sampler does not read it).
#include <pbrt/util/pmj02tables.h>
namespace pbrt {
PBRT_CONST uint32_t pmj02bnSamples[nPMJ02bnSets][nPMJ02bnSamples][2] = {};
}  // namespace pbrt
EOF
        fi
    fi
done

echo "== cmake configure in $BUILD"
mkdir -p "$BUILD"
nice -n 19 cmake -S "$SRC" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release \
    -DGLFW_BUILD_WAYLAND=OFF -DGLFW_BUILD_X11=ON -DBUILD_TESTING=OFF >"$PREFIX/cmake-configure.log" 2>&1 \
    || { tail -30 "$PREFIX/cmake-configure.log" >&2; die "cmake configure failed (log: $PREFIX/cmake-configure.log)"; }
grep -E 'OpenEXR|CUDA|zlib' "$PREFIX/cmake-configure.log" | head -5 || true

echo "== build pbrt_exe with $JOBS jobs under nice -n 19 (about 11 min on 2 cores)"
nice -n 19 cmake --build "$BUILD" --target pbrt_exe -j "$JOBS" >"$PREFIX/cmake-build.log" 2>&1 \
    || { tail -30 "$PREFIX/cmake-build.log" >&2; die "build failed (log: $PREFIX/cmake-build.log)"; }

mkdir -p "$PREFIX/bin"
ln -sf "$BUILD/pbrt" "$PREFIX/bin/pbrt"
"$PREFIX/bin/pbrt" --help 2>&1 | head -1 || true
echo "pbrt-v4: $PREFIX/bin/pbrt"
echo "done"
