#!/usr/bin/env bash
# Make ROS 1 (Debian's Noetic-era packages) importable from the project venv.
#
# usage: bash scripts/install_ros.sh [VENV]      (default VENV: .venv)
#
# ROS 1 comes from Debian (apt), built for /usr/bin/python3 (3.11), while the
# venv runs pyenv's 3.11.x with its own numpy/torch. Rather than putting all of
# /usr/lib/python3/dist-packages on the venv's path (which would also expose
# Debian's unrelated packages and their .dist-info metadata to pip), this
# script links only the *modules* of the ROS packages and their Python
# dependencies into VENV/ros_dist_packages/ and adds that folder with a .pth
# file. The folder is appended after site-packages, so whatever the venv
# already has (numpy, yaml, dateutil, ...) still comes from the venv.
#
# Idempotent: installs only missing debs, runs `apt-get update` only when a
# package has no install candidate, and rewrites the links and the .pth.
# If ROS cannot be installed (not root, no apt, no network) it prints a
# warning and exits 0, so `make test` goes on and the ROS tests skip with a
# reason; set SCANNAV_REQUIRE_ROS=1 to make that an error instead.
set -euo pipefail

VENV="${1:-.venv}"
DIST=/usr/lib/python3/dist-packages
DEBS=(
  ros-core python3-rospy python3-rosbag python3-rostopic
  python3-std-msgs python3-sensor-msgs python3-geometry-msgs python3-nav-msgs
  python3-trajectory-msgs python3-tf2-msgs python3-diagnostic-msgs
)

fail() {
  echo "install_ros.sh: $*" >&2
  if [[ "${SCANNAV_REQUIRE_ROS:-0}" == "1" ]]; then exit 1; fi
  echo "install_ros.sh: continuing without ROS; tests/ros will be skipped" >&2
  exit 0
}

[[ -x "$VENV/bin/python" ]] || { echo "install_ros.sh: no venv at $VENV (run make venv first)" >&2; exit 1; }

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }

missing=()
for p in "${DEBS[@]}"; do installed "$p" || missing+=("$p"); done

if ((${#missing[@]})); then
  command -v apt-get >/dev/null || fail "apt-get not found; cannot install ${missing[*]}"
  SUDO=""
  if [[ "$(id -u)" != "0" ]]; then
    if command -v sudo >/dev/null && sudo -n true 2>/dev/null; then SUDO="sudo -n"; else
      fail "need root (or passwordless sudo) to apt-get install ${missing[*]}"
    fi
  fi
  # Refresh the package lists only if one of the debs has no candidate.
  for p in "${missing[@]}"; do
    cand="$(apt-cache policy "$p" 2>/dev/null | awk '/Candidate:/ {print $2}')"
    if [[ -z "$cand" || "$cand" == "(none)" ]]; then
      echo "install_ros.sh: apt-get update (no candidate for $p)"
      $SUDO apt-get update -qq || fail "apt-get update failed"
      break
    fi
  done
  echo "install_ros.sh: apt-get install ${missing[*]}"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" \
    || fail "apt-get install ${missing[*]} failed"
fi

# Python packages in the dependency closure of the ROS debs.
mapfile -t pydebs < <(apt-cache depends --recurse --installed --no-recommends --no-suggests \
  --no-conflicts --no-breaks --no-replaces --no-enhances "${DEBS[@]}" 2>/dev/null \
  | grep -E '^python3-' | sort -u)

PURELIB="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
SHIM="$(cd "$VENV" && pwd)/ros_dist_packages"
PTH="$PURELIB/scannav_ros.pth"

# Rebuild the link folder from scratch (atomically: build aside, then swap).
tmp="$(mktemp -d "$SHIM.tmp.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
for deb in "${pydebs[@]}"; do
  dpkg -L "$deb" 2>/dev/null | grep -E "^$DIST/[^/]+$" || true
done | sort -u | while read -r path; do
  name="$(basename "$path")"
  case "$name" in
    *.dist-info|*.egg-info|*.pth|__pycache__) continue ;;  # metadata stays invisible to pip
  esac
  [[ -e "$path" ]] && ln -sfn "$path" "$tmp/$name"
done
rm -rf "$SHIM"
mv "$tmp" "$SHIM"
trap - EXIT
chmod 755 "$SHIM"

# A .pth line is appended to sys.path after site-packages: the venv wins.
printf '%s\n' "$SHIM" > "$PTH.tmp" && mv "$PTH.tmp" "$PTH"

# Verify: ROS imports work and numpy/torch still come from the venv.
"$VENV/bin/python" - "$PURELIB" <<'EOF' || fail "ROS import check failed"
import sys
purelib = sys.argv[1]
import importlib.util
import rospy, rosbag, rosgraph, genpy  # noqa: F401
import std_msgs.msg, sensor_msgs.msg, geometry_msgs.msg, nav_msgs.msg  # noqa: F401
import trajectory_msgs.msg, tf2_msgs.msg, diagnostic_msgs.msg  # noqa: F401
# The venv's own packages must still win over Debian's (find_spec: no need to import torch).
for name in ("numpy", "yaml", "torch", "dateutil"):
    spec = importlib.util.find_spec(name)
    if spec is not None:
        assert spec.origin.startswith(purelib), f"{name} comes from {spec.origin}, not the venv"
print(f"install_ros.sh: ROS OK in {sys.prefix} (rospy from {rospy.__file__}; numpy, yaml, torch from the venv)")
EOF
