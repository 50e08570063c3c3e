#!/usr/bin/env bash
# Make a venv with legible_nav pip-installed an ament prefix of the package, as a colcon
# install space is, and write PREFIX/legible_nav.env, which puts PREFIX on AMENT_PREFIX_PATH:
# ROS 2 tools beside the venv (`ros2 run legible_nav planner`, `ros2 pkg prefix legible_nav`)
# then find the package. scripts/setup_venv.sh runs it; it prints the env file's path.
#
# Usage: scripts/venv_env.sh VENV [PREFIX]   (PREFIX: default VENV, where pip puts setup.py's
# data files when it installs them)
# pip's editable install installs neither setup.py's data_files nor lib/legible_nav, so this
# makes (leaving files a regular install put there alone):
#   PREFIX/share/ament_index/resource_index/packages/legible_nav   the index entry (empty)
#   PREFIX/share/legible_nav/package.xml, config   links to the source tree's
#   PREFIX/lib/legible_nav/NAME   links to VENV/bin/NAME, each of the package's executables
set -euo pipefail
case "${1:-}" in -h|--help) sed -n '2,/^set -/{/^set -/d;s/^# \{0,1\}//;p}' "$0"; exit 0 ;; esac
if [ $# -lt 1 ] || [ $# -gt 2 ] || [ ! -x "$1/bin/python" ]; then
  echo "[venv_env] usage: $0 VENV [PREFIX] (VENV: a venv with legible_nav installed)" >&2
  exit 2
fi
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$(cd "$1" && pwd)"
prefix="${2:-$venv}"
mkdir -p "$prefix"
prefix="$(cd "$prefix" && pwd)"

# link TARGET LINK: (re)point LINK at TARGET unless LINK is a real file or directory.
link() {
  if [ -L "$2" ] || [ ! -e "$2" ]; then
    mkdir -p "$(dirname "$2")"
    ln -sfn "$1" "$2"
  fi
}

# The executables: the console scripts setup.py declares, as pip installed them.
mapfile -t executables < <("$venv/bin/python" - <<'PY'
from importlib.metadata import entry_points
for ep in entry_points(group='console_scripts'):
    if ep.value.startswith('legible_nav.'):
        print(ep.name)
PY
)
if [ "${#executables[@]}" = 0 ]; then
  echo "[venv_env] legible_nav is not installed in $venv (scripts/setup_venv.sh)" >&2
  exit 1
fi
for name in "${executables[@]}"; do
  [ -x "$venv/bin/$name" ] || { echo "[venv_env] no $venv/bin/$name" >&2; exit 1; }
  link "$venv/bin/$name" "$prefix/lib/legible_nav/$name"
done
index="$prefix/share/ament_index/resource_index/packages"
mkdir -p "$index"
[ -e "$index/legible_nav" ] || : >"$index/legible_nav"
link "$repo/package.xml" "$prefix/share/legible_nav/package.xml"
link "$repo/config" "$prefix/share/legible_nav/config"

env_file="$prefix/legible_nav.env"
quoted="'${prefix//\'/\'\\\'\'}'"
venv_quoted="'${venv//\'/\'\\\'\'}'"
cat >"$env_file" <<ENV
# legible_nav's venv as an ament prefix (written by scripts/venv_env.sh). Source it in bash or
# sh (after /opt/ros/jazzy/setup.bash when you use that too): ROS 2 tools find legible_nav.
case ":\${AMENT_PREFIX_PATH:-}:" in
  *:$quoted:*) ;;
  *) AMENT_PREFIX_PATH=$quoted\${AMENT_PREFIX_PATH:+:\$AMENT_PREFIX_PATH}; export AMENT_PREFIX_PATH ;;
esac
LEGIBLE_NAV_VENV=$venv_quoted; export LEGIBLE_NAV_VENV
ENV
echo "$env_file"
