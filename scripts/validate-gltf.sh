#!/usr/bin/env bash
# Validate glTF files (.glb, .gltf) with the Khronos glTF validator: prints each file's
# errors, warnings and infos, exits 1 if any file has an error.
# Usage: scripts/validate-gltf.sh FILE...
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
bash "$here/ensure-gltf-validator.sh" >&2
if [ ! -d "$here/../.tools/gltf-validator/node_modules/gltf-validator" ]; then
    echo "the glTF validator is not installed (scripts/ensure-gltf-validator.sh)" >&2
    exit 2
fi
exec node "$here/validate-gltf.cjs" "$@"
