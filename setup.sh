#!/usr/bin/env bash
# Sets up everything on a fresh Debian machine: Graphviz (for diagram pictures) and a virtual
# environment in .venv with this package and its dependencies. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v dot >/dev/null 2>&1; then
  echo "setup: installing Debian's graphviz"
  if [ "$(id -u)" -eq 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq graphviz >/dev/null
fi
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# torch and torchvision first, pinned to the builds that lie on this machine's disk.
.venv/bin/python -m pip install -q "torch==2.14.1" "torchvision==0.29.1"
# ray: the optional backend for clusters (--backend ray); its tests run it on a local instance.
.venv/bin/python -m pip install -q -e ".[test,ray]"
echo "setup: done (.venv)"
