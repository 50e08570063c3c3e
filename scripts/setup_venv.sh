#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment and install legible_nav into it with
# the ROS 2 Jazzy wheels from PyPI. Usage: scripts/setup_venv.sh [EXTRAS]   (default ros,test)
# The venv lives in $LEGIBLE_NAV_VENV (default: .venv in the repository). Prints its path last.
# It is also made an ament prefix of legible_nav (scripts/venv_env.sh): `source
# VENV/legible_nav.env` puts it on AMENT_PREFIX_PATH, for `ros2 run legible_nav NAME`.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${LEGIBLE_NAV_VENV:-$repo/.venv}"
extras="${1:-ros,test}"
python="${PYTHON:-python3}"
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv" >&2
fi
# Reinstall only when the dependency declaration changed or an extra is not installed yet.
stamp="$venv/.legible_nav_stamp"
hash="$(cat "$repo/setup.py" "$repo/package.xml" | sha256sum | cut -c1-16)"
installed=""
if [ -f "$stamp" ] && [ "$(head -n 1 "$stamp")" = "$hash" ]; then
  installed="$(tail -n 1 "$stamp")"
fi
missing=0
for extra in ${extras//,/ }; do
  case ",$installed," in *",$extra,"*) ;; *) missing=1 ;; esac
done
if [ -z "$installed" ] || [ "$missing" = 1 ]; then
  all="$extras${installed:+,$installed}"
  echo "[setup_venv] installing legible_nav[$all] into $venv (first time: a few minutes)" >&2
  "$venv/bin/python" -m pip install --quiet --upgrade pip >&2
  "$venv/bin/python" -m pip install --quiet -e "$repo[$all]" >&2
  printf '%s\n%s\n' "$hash" "$all" > "$stamp"
fi
env_file="$("$repo/scripts/venv_env.sh" "$venv")"
echo "[setup_venv] for ROS 2 tools (ros2 run legible_nav ...): source $env_file" >&2
echo "$venv"
