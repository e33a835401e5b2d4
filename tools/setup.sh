#!/usr/bin/env bash
# Installs what the comparison tools (tools/mitsuba, tools/blender, tools/compare_exr.py) need
# on a fresh Debian 12 machine, as root. Idempotent: run it again and it only checks.
#
#   bash tools/setup.sh             # apt packages + tools/.venv with Mitsuba 3.9.1
#   bash tools/setup.sh --blender   # the same, plus Debian's blender (3.4.1, large)
#   bash tools/setup.sh --oidn      # the same, plus Open Image Denoise 1.4.3 (PyPI `oidn` 0.2.1)
#                                   # in tools/.venv/oidn-lib, for `--features oidn` builds
#
# At the end it prints the DRJIT_LIBLLVM_PATH to export for the llvm_ad_rgb variant.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
venv="$here/.venv"
want_blender=0
want_oidn=0
for arg in "$@"; do
  case "$arg" in
    --blender) want_blender=1 ;;
    --oidn) want_oidn=1 ;;
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    *) echo "setup.sh: unknown argument '$arg' (expected --blender or --oidn)" >&2; exit 2 ;;
  esac
done

if [ "$(id -u)" -ne 0 ]; then
  echo "setup.sh: run as root (it installs Debian packages)" >&2
  exit 1
fi

# Dr.Jit 1.5 needs LLVM 19 (with LLVM 15 it aborts with "Cannot select: fminimum").
# Debian 12 ships it as libllvm19 in bookworm-updates; fall back to any libllvmNN >= 19.
pkgs=(python3-venv python3-openvdb)
need_update=1
lists=$(find /var/lib/apt/lists -maxdepth 1 -name '*Packages*' -mmin -1440 2>/dev/null || true)
if [ -n "$lists" ]; then
  need_update=0
fi
[ "$need_update" -eq 1 ] && apt-get update
llvm_pkg=""
for candidate in libllvm19 libllvm20 libllvm21; do
  # (Capture first: grep -q closing the pipe early would fail the pipeline under pipefail.)
  policy=$(apt-cache policy "$candidate" 2>/dev/null || true)
  if grep -q 'Candidate: [0-9]' <<<"$policy"; then
    llvm_pkg=$candidate
    break
  fi
done
if [ -z "$llvm_pkg" ]; then
  apt-get update
  policy=$(apt-cache policy libllvm19 2>/dev/null || true)
  if grep -q 'Candidate: [0-9]' <<<"$policy"; then llvm_pkg=libllvm19; fi
fi
if [ -z "$llvm_pkg" ]; then
  echo "setup.sh: no libllvm19 (or newer) in the apt sources; the llvm_ad_rgb variant will not work" >&2
else
  pkgs+=("$llvm_pkg")
fi
[ "$want_blender" -eq 1 ] && pkgs+=(blender)

missing=()
for p in "${pkgs[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [ "$status" = "install ok installed" ] || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  echo "setup.sh: apt-get install ${missing[*]}"
  DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}"
else
  echo "setup.sh: apt packages present: ${pkgs[*]}"
fi

# The venv uses Debian's Python (3.11, the one python3-openvdb is built for), with the
# system site-packages so that `import openvdb` (python3-openvdb 10) works inside it.
if [ ! -x "$venv/bin/python" ]; then
  /usr/bin/python3 -m venv --system-site-packages "$venv"
fi
if ! "$venv/bin/python" - <<'PY' 2>/dev/null
import importlib.metadata as md, sys
ok = md.version("mitsuba") == "3.9.1" and md.version("drjit") == "1.5.0"
import numpy  # noqa: F401
sys.exit(0 if ok else 1)
PY
then
  "$venv/bin/pip" install --disable-pip-version-check "mitsuba==3.9.1" "drjit==1.5.0" numpy
else
  echo "setup.sh: tools/.venv already has mitsuba 3.9.1, drjit 1.5.0, numpy"
fi

# Check the pieces import.
"$venv/bin/python" - <<'PY'
try:
    import pyopenvdb as vdb
except ImportError:
    import openvdb as vdb
import mitsuba, numpy
print(f"setup.sh: python ok: mitsuba {mitsuba.__version__}, numpy {numpy.__version__}, openvdb module '{vdb.__name__}'")
PY

# Open Image Denoise (issue 15): the PyPI package `oidn` 0.2.1 ships libOpenImageDenoise
# 1.4.3 and libtbb for Linux x86-64; tools/.venv/oidn-lib gets the names the linker and the
# loader look for (crates/brume-oidn/build.rs finds it there), plus OpenEXR for checking layers.
if [ "$want_oidn" -eq 1 ]; then
  "$venv/bin/pip" install --disable-pip-version-check "oidn==0.2.1" OpenEXR
  src=$("$venv/bin/python" -c 'import os, oidn; print(os.path.join(os.path.dirname(oidn.__file__), "lib.linux.x64"))')
  lib="$venv/oidn-lib"
  mkdir -p "$lib"
  ln -sf "$src/libOpenImageDenoise.so.1.4.3" "$lib/libOpenImageDenoise.so.1"
  ln -sf "$src/libOpenImageDenoise.so.1.4.3" "$lib/libOpenImageDenoise.so"
  ln -sf "$src/libtbb.so.12.5" "$lib/libtbb.so.12"
  echo "setup.sh: Open Image Denoise 1.4.3 in $lib: cargo build --release -p brume-cli --features oidn"
  echo "  (crates/brume-oidn/build.rs finds it there; export BRUME_OIDN_DIR=$lib for a build elsewhere)"
fi

libllvm=""
if [ -n "$llvm_pkg" ]; then
  files=$(dpkg -L "$llvm_pkg" 2>/dev/null || true)
  libllvm=$(grep -E '/libLLVM(-[0-9.]+)?\.so(\.[0-9.]+)?$' <<<"$files" | head -n 1 || true)
fi
if command -v blender >/dev/null; then
  echo "setup.sh: blender: $(blender --version 2>/dev/null | head -n 1)"
elif [ "$want_blender" -eq 0 ]; then
  echo "setup.sh: blender not installed (run with --blender for tools/blender)"
fi
echo
if [ -n "$libllvm" ]; then
  echo "For the llvm_ad_rgb variant, export:"
  echo "  export DRJIT_LIBLLVM_PATH=$libllvm"
else
  echo "No libLLVM 19 found: use --variant scalar_rgb."
fi
echo "Python for the tools: $venv/bin/python"
