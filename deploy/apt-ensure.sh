#!/usr/bin/env bash
# Install the Debian packages of deploy/apt-packages.txt that are missing, before any pip work (make setup).
# As root: apt-get installs them. Otherwise: stop at once and print the one apt-get line to run.
set -euo pipefail
cd "$(dirname "$0")/.."
want=$(grep -v '^\s*#' deploy/apt-packages.txt | tr -s ' \n' ' ')
missing=""
for p in $want; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
    echo "missing Debian packages; run as root, then make setup again:" >&2
    echo "  apt-get update && apt-get install -y --no-install-recommends$missing" >&2
    exit 1
fi
echo "installing Debian packages:$missing"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends $missing >/dev/null
