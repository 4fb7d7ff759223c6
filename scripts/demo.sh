#!/usr/bin/env bash
# make demo: the main job on the embedded default rig.
set -euo pipefail
TPMGEN=${1:-tpmgen}
echo "== rig"; "$TPMGEN" rig show
