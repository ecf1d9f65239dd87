#!/usr/bin/env bash
# The Khronos glTF validator (npm package gltf-validator) for the GLB tests and
# scripts/validate-gltf.sh, installed with the machine's npm into .tools/ (ignored by git).
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION=2.0.0-dev.3.10
DIR=.tools/gltf-validator
if [ -f "$DIR/node_modules/gltf-validator/package.json" ] &&
    grep -q "\"version\": \"$VERSION\"" "$DIR/node_modules/gltf-validator/package.json"; then
    exit 0
fi
if ! command -v npm >/dev/null; then
    echo "the glTF validator needs node and npm (Debian: apt-get install nodejs npm)" >&2
    exit 0  # its tests skip, as the browser tests do without Chromium
fi
echo "installing gltf-validator $VERSION into $DIR"
mkdir -p "$DIR"
npm install --prefix "$DIR" --no-audit --no-fund --silent "gltf-validator@$VERSION"
