#!/usr/bin/env bash
# Installs what tests/slurm.rs needs: Debian's slurm-wlm (slurmctld, slurmd,
# sbatch, scancel, squeue) and munge. Called by .ci/run, and by the test
# itself when sbatch is missing. Exits non-zero, saying why, when it cannot.
set -euo pipefail
need=(sbatch scancel squeue sinfo slurmctld slurmd munged)
missing=()
for c in "${need[@]}"; do
  command -v "$c" >/dev/null || missing+=("$c")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
echo "slurm test: missing ${missing[*]}; installing slurm-wlm and munge" >&2
if [ "$(id -u)" -ne 0 ]; then
  echo "slurm test: not root, cannot install; run: sudo apt-get install slurm-wlm munge" >&2
  exit 1
fi
if ! command -v apt-get >/dev/null; then
  echo "slurm test: no apt-get on this machine; install Slurm (slurmctld, slurmd, sbatch) and munge" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
for c in "${need[@]}"; do
  command -v "$c" >/dev/null || { echo "slurm test: $c still missing after install" >&2; exit 1; }
done
