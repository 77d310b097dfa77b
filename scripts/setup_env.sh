#!/usr/bin/env bash
# Create the project environment in .venv (when missing or older than the pins)
# and make sure Open3D can import. Safe to run again: it does nothing when
# everything is in place. Used by both README commands (make figures, make test).
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
STAMP=.venv/.iiir-installed

if [ ! -x .venv/bin/python ] || [ ! -f "$STAMP" ] \
   || [ constraints.txt -nt "$STAMP" ] || [ pyproject.toml -nt "$STAMP" ]; then
  echo "setting up .venv (pinned by constraints.txt) ..."
  [ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
  # torch first, from the pin, by pip: on these machines torch==2.13.0 is a local CPU
  # wheel that only pip looks for; an unpinned torch would pull a multi-GB CUDA build.
  .venv/bin/python -m pip install --quiet --disable-pip-version-check \
      -c constraints.txt "torch==2.13.0"
  # then everything else under the same pins by uv (PyPI's `uv`, which honours the
  # constraints file: 42 s against pip's 118 s for a fresh environment here); pip where uv
  # cannot be installed
  if .venv/bin/python -m pip install --quiet --disable-pip-version-check \
      -c constraints.txt uv 2>/dev/null; then
    # an environment made with Open3D's CUDA build before: open3d-cpu takes its place
    if [ "$(uname -s)-$(uname -m)" = "Linux-x86_64" ] \
       && .venv/bin/python -m pip show --quiet open3d >/dev/null 2>&1; then
      .venv/bin/uv pip uninstall --quiet --python .venv/bin/python open3d open3d-cpu
    fi
    .venv/bin/uv pip install --quiet --python .venv/bin/python \
        -c constraints.txt -e ".[dev]"
  else
    .venv/bin/python -m pip install --quiet --disable-pip-version-check \
        -c constraints.txt -e ".[dev]"
  fi
  touch "$STAMP"
fi

# Open3D's wheel links libusb-1.0 at import time (Debian package libusb-1.0-0).
if ! import_error=$(.venv/bin/python -c "import open3d" 2>&1); then
  if [[ "$import_error" == *libusb* ]]; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
      echo "installing Debian's libusb-1.0-0 for Open3D ..."
      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
    else
      echo "Open3D needs libusb-1.0 (Debian/Ubuntu: sudo apt-get install libusb-1.0-0); see environment.md" >&2
      exit 1
    fi
  fi
  .venv/bin/python -c "import open3d" || { echo "Open3D cannot be imported; see environment.md" >&2; exit 1; }
fi

# JupyterLab opens clean. Dash, which Open3D pulls in, leaves an old-style lab extension
# that JupyterLab would ask to rebuild at every start (needing Node); iiir uses no Dash.
# Keep the archive out of the environment, and turn the build check and the news prompt off
# in the environment's own Jupyter configuration (idempotent, every run).
rm -f .venv/share/jupyter/lab/extensions/dash-jupyterlab.tgz
mkdir -p .venv/etc/jupyter/labconfig .venv/share/jupyter/lab/settings
printf '{\n  "buildCheck": false,\n  "buildAvailable": false\n}\n' \
  > .venv/etc/jupyter/labconfig/page_config.json
printf '{\n  "@jupyterlab/apputils-extension:notification": {\n    "fetchNews": "false",\n    "checkForUpdates": false\n  }\n}\n' \
  > .venv/share/jupyter/lab/settings/overrides.json

# The browser test (tests/test_browser.py) drives Debian's Chromium with its driver.
if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing Debian's chromium and chromium-driver for the browser test ..."
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null; } \
      || echo "note: installing chromium failed; the browser test will be skipped" >&2
  else
    echo "note: chromium and chromium-driver are missing (sudo apt-get install chromium chromium-driver); the browser test will be skipped" >&2
  fi
fi
