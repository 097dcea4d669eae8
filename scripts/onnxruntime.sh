#!/usr/bin/env bash
# Ensures the ONNX Runtime shared library that russ-infer loads is in the local cache, and prints
# its absolute path on stdout (nothing else goes to stdout, so `export RUSS_ORT_LIB=$(...)` works).
#
# The library comes from the PyPI wheel `onnxruntime==1.31.1`: the wheel carries
# `onnxruntime/capi/libonnxruntime.so.1.31.1` (no unversioned symlink). Idempotent: a library
# already in the cache is reused without touching the network.
#
# Cache: ${RUSS_CACHE_DIR:-$HOME/.cache/gaze-russ}/onnxruntime-1.31.1/libonnxruntime.so.1.31.1
set -euo pipefail

ORT_VERSION="1.31.1"
CACHE_ROOT="${RUSS_CACHE_DIR:-$HOME/.cache/gaze-russ}"
LIB_DIR="$CACHE_ROOT/onnxruntime-$ORT_VERSION"
LIB_NAME="libonnxruntime.so.$ORT_VERSION"
LIB_PATH="$LIB_DIR/$LIB_NAME"

PYTHON="${PYTHON:-python3}"

if [[ ! -s "$LIB_PATH" ]]; then
    command -v "$PYTHON" >/dev/null || { echo "error: $PYTHON not found (needed for pip)" >&2; exit 1; }
    mkdir -p "$LIB_DIR"
    TMP="$(mktemp -d)"
    trap 'rm -rf "$TMP"' EXIT
    echo "downloading onnxruntime==$ORT_VERSION wheel from PyPI ..." >&2
    "$PYTHON" -m pip download --quiet --no-deps --dest "$TMP" "onnxruntime==$ORT_VERSION" >&2
    shopt -s nullglob
    WHEELS=("$TMP"/onnxruntime-"$ORT_VERSION"-*.whl)
    if [[ ${#WHEELS[@]} -ne 1 ]]; then
        echo "error: expected one onnxruntime-$ORT_VERSION wheel in $TMP, found ${#WHEELS[@]}" >&2
        exit 1
    fi
    # Extract to a temporary name first, then rename: an interrupted run never leaves a truncated
    # library at the final path that a later run would take as valid.
    "$PYTHON" - "${WHEELS[0]}" "onnxruntime/capi/$LIB_NAME" "$LIB_PATH.partial" <<'PY'
import shutil, sys, zipfile
wheel, member, dest = sys.argv[1:4]
with zipfile.ZipFile(wheel) as z:
    try:
        src = z.open(member)
    except KeyError:
        sys.exit(f"error: {member} is not in {wheel}")
    with src, open(dest, "wb") as out:
        shutil.copyfileobj(src, out)
PY
    mv "$LIB_PATH.partial" "$LIB_PATH"
fi

if [[ ! -s "$LIB_PATH" ]]; then
    echo "error: $LIB_PATH is missing or empty" >&2
    exit 1
fi
# Check that the file is a loadable shared library exporting the ONNX Runtime entry point.
"$PYTHON" - "$LIB_PATH" <<'PY' >&2
import ctypes, sys
lib = ctypes.CDLL(sys.argv[1])
if not hasattr(lib, "OrtGetApiBase"):
    sys.exit(f"error: {sys.argv[1]} does not export OrtGetApiBase")
PY
cd "$LIB_DIR" && echo "$(pwd -P)/$LIB_NAME"
