#!/usr/bin/env bash
# Fill ./wheelhouse for the air-gapped image builds (make wheelhouse).
#
#   wheelhouse/bikvil/      the bikvil packages built as wheels (the "code" layer of the images)
#   wheelhouse/deps/        every third-party wheel the images need (the "dependency" layer)
#   wheelhouse/req/<s>.txt  the pinned third-party closure of image <s> (installed before the code)
#   wheelhouse/img/<s>/     hard links of exactly the wheels of image <s> + req.txt (its build context part, so a
#                           new dependency of one service rebuilds only that service's dependency layer)
#   wheelhouse/code/<s>/    hard links of the bikvil wheels image <s> installs (proto, shared, <s>): its code layer
#   wheelhouse/constraints-{main,handpose}.txt  the pins used (the host's tested .venv / .venv-handpose)
#
# The wheels are resolved by the host's Python, which must be the image's Python (3.11 on bookworm,
# glibc 2.36): check below. Environment: PY (default .venv/bin/python), HANDPOSE_PY (.venv-handpose/bin/python),
# WHEELHOUSE (./wheelhouse).
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PY:-.venv/bin/python}"
HANDPOSE_PY="${HANDPOSE_PY:-.venv-handpose/bin/python}"
WH="${WHEELHOUSE:-wheelhouse}"
MAIN_SERVICES="router ingest tracking learner controller recorder"
WANT_PY="3.11"

have=$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
[ "$have" = "$WANT_PY" ] || { echo "wheelhouse: $PY is Python $have, the images run $WANT_PY" >&2; exit 2; }
start=$(date +%s)
mkdir -p "$WH/bikvil" "$WH/deps" "$WH/req"
rm -f "$WH"/bikvil/*.whl

# 1. our packages as wheels (no deps: they come from the index below); fixed zip times, so unchanged code gives
#    byte-identical wheels and the images' code layers stay cached
export SOURCE_DATE_EPOCH="${SOURCE_DATE_EPOCH:-315532800}"
dirs="./proto ./shared ./services/handpose"
for s in $MAIN_SERVICES; do dirs="$dirs ./services/$s"; done
# (with the venv's setuptools when it has one: an isolated build env per package costs ~10 s each)
iso="--no-build-isolation"; "$PY" -c 'import setuptools' 2>/dev/null || iso=""
# setuptools builds in <package>/build/ (gitignored); a stale one would put deleted modules into the wheel
for d in $dirs; do rm -rf "$d/build"; done
"$PY" -m pip wheel -q --no-deps $iso -w "$WH/bikvil" $dirs
for d in $dirs; do rm -rf "$d/build"; done
for s in $MAIN_SERVICES handpose; do
    rm -rf "$WH/code/$s"; mkdir -p "$WH/code/$s"
    ln "$WH"/bikvil/bikvil_proto-*.whl "$WH"/bikvil/bikvil_shared-*.whl "$WH"/bikvil/bikvil_"$s"-*.whl "$WH/code/$s/"
done

# 2. pins: what the host environments run and the tests pass with (editable bikvil lines dropped)
pins() { "$1" -m pip freeze --exclude-editable | grep -vE '^(#|-e |bikvil)' | grep -v ' @ ' || true; }
pins "$PY" > "$WH/constraints-main.txt"
if [ -x "$HANDPOSE_PY" ]; then pins "$HANDPOSE_PY" > "$WH/constraints-handpose.txt"
else printf 'numpy<2\nmediapipe==0.10.21\n' > "$WH/constraints-handpose.txt"; fi
# torch: the local CPU build only (an unpinned torch pulls the CUDA one)
grep -q '^torch==' "$WH/constraints-main.txt" || echo 'torch==2.13.0' >> "$WH/constraints-main.txt"

# the dependency layer is redone only when the pins or a pyproject changed (the code wheels always are)
stamp=$(cat "$WH"/constraints-*.txt proto/pyproject.toml shared/pyproject.toml services/*/pyproject.toml | sha256sum | cut -c1-16)
if [ "${WHEELHOUSE_FORCE:-0}" != 1 ] && [ -f "$WH/req/.stamp" ] && [ "$(cat "$WH/req/.stamp")" = "$stamp" ]; then
    echo "wheelhouse: dependencies unchanged (WHEELHOUSE_FORCE=1 refetches); bikvil wheels rebuilt in $(( $(date +%s) - start )) s"
    exit 0
fi

# 3. third-party wheels (pip wheel = pip download, plus building any sdist-only package into a wheel)
fetch() {  # constraints, packages...
    local c="$1"; shift
    "$PY" -m pip wheel -q -w "$WH/deps" -f "$WH/bikvil" -c "$c" "$@"
}
fetch "$WH/constraints-main.txt" $(for s in $MAIN_SERVICES; do echo "bikvil-$s"; done)
fetch "$WH/constraints-handpose.txt" bikvil-handpose
rm -f "$WH"/deps/bikvil_*.whl

# 4. the pinned closure of each image, resolved offline from the wheelhouse alone
closure() {  # service constraints → req/<s>.txt and img/<s>/ (hard links of exactly its wheels + req.txt)
    "$PY" -m pip install -q --dry-run --ignore-installed --no-index -f "$WH/deps" -f "$WH/bikvil" -c "$2" \
        --report "$WH/req/$1.json" "bikvil-$1"
    rm -rf "$WH/img/$1"; mkdir -p "$WH/img/$1"
    "$PY" - "$WH/req/$1.json" "$WH/img/$1" > "$WH/req/$1.txt" <<'PYEOF'
import json, os, sys, urllib.parse, urllib.request
for item in json.load(open(sys.argv[1]))["install"]:
    m = item["metadata"]
    if not m["name"].lower().startswith("bikvil"):
        print(f'{m["name"]}=={m["version"]}')
        src = urllib.request.url2pathname(urllib.parse.urlparse(item["download_info"]["url"]).path)
        os.link(src, os.path.join(sys.argv[2], os.path.basename(src)))
PYEOF
    cp "$WH/req/$1.txt" "$WH/img/$1/req.txt"
    rm -f "$WH/req/$1.json"
}
for s in $MAIN_SERVICES; do closure "$s" "$WH/constraints-main.txt"; done
closure handpose "$WH/constraints-handpose.txt"
if grep -qi '^opencv-python-headless' "$WH/req/handpose.txt"; then
    echo "wheelhouse: handpose must not get opencv-python-headless beside mediapipe" >&2; exit 3
fi
echo "$stamp" > "$WH/req/.stamp"
echo "wheelhouse: $(ls "$WH"/deps | wc -l) dependency wheels, $(ls "$WH"/bikvil | wc -l) bikvil wheels," \
     "$(du -sh "$WH" | cut -f1), $(( $(date +%s) - start )) s"
