#!/usr/bin/env bash
# One headless closed-loop episode over ROS 2: simulator (simulated human, lockstep) +
# planner + recorder. Waits for the episode to end, stops every node, leaves a closed bag,
# and prints, as its last line, the episode's metrics as one JSON object (the schema of
# `python -m legible_nav episode --json`; lockstep makes them equal to that in-process
# episode for the same scenario and seed, apart from the planning times).
#
# Usage: scripts/run_episode.sh [--human MODE] [--scenario SPEC | --scenario-file FILE]
#                               [--method METHOD] [--seed N] [--out DIR]
#   --human      ibr (default), oc, less_cooperative, unaware, constant_velocity
#   --scenario   head-on:K (default head-on:0) or a scenario file
#   --method     the planner's method preset: ours (default), oc, vibr, sfm, hj
#   --out        output directory (default runs/episode_<time>): bag/, metrics.json,
#                run.png, logs/
# Environment: ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE (default: a domain of its own,
# LOCALHOST), LEGIBLE_NAV_VENV (the venv), LN_EPISODE_TIMEOUT (s, default 600).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"

human=ibr
scenario=head-on:0
method=ours
seed=0
out=""
ln_parse_args --human human --scenario scenario --scenario-file scenario --method method \
  --seed seed --out out -- "$@"
ln_prepare_out episode
rm -f "$out/metrics.json"

# The scenario's agents: topic ids for the planner and the recorder; walls for the planner.
case "$scenario" in
  head-on:*) ;;
  *) [ -f "$scenario" ] || { ln_log "no scenario file $scenario"; exit 2; }
     scenario="$(cd "$(dirname "$scenario")" && pwd)/$(basename "$scenario")" ;;
esac
agents="$("$ln_py" - "$scenario" <<'EOF'
import sys
from legible_nav.sim.scenarios import parse_scenario
try:
    s = parse_scenario(sys.argv[1])
except ValueError as err:
    sys.exit(f'error: {err}')
h = ['human'] if len(s.humans) == 1 else [f'human_{i}' for i in range(len(s.humans))]
p = [f'peripheral_{i}' for i in range(len(s.peripheral))]
print(','.join(h), ','.join(p) or '-', 'walls' if s.walls else '-')
EOF
)" || { ln_log "bad scenario $scenario"; exit 2; }
read -r humans peripheral walls <<<"$agents"
planner_agents=(-p "humans:=[$humans]")
topics="[odom, goal_pose, cmd_vel, local_plan, markers, /diagnostics, /clock, episode/metrics"
ids="$humans"
if [ "$peripheral" != - ]; then
  planner_agents+=(-p "peripheral:=[$peripheral]")
  ids="$ids,$peripheral"
fi
[ "$walls" = - ] || planner_agents+=(-p "walls_file:=$scenario")
# The simulator starts stepping only once the recorder listens to the planner's topics and
# to its own (discovery can take seconds on a loaded machine), so the bag is complete.
recorded="[cmd_vel, local_plan, markers, /diagnostics, /clock"
for id in ${ids//,/ }; do
  topics="$topics, $id/pose, $id/twist, $id/odom, $id/goal_pose, $id/predicted_path"
  recorded="$recorded, $id/odom, $id/predicted_path"
done
topics="$topics]"
recorded="$recorded]"

ln_ros_defaults
ln_install_traps
mapfile -t simulator < <(ln_node_command simulator)

ln_start_recorder_and_planner "$topics" "$method" "${planner_agents[@]}"
ln_start simulator "$out/logs/simulator.log" "${simulator[@]}" --ros-args \
  --params-file "$ln_config/simulator.yaml" -p mode:=lockstep -p scenario:="$scenario" \
  -p human_mode:="$human" -p seed:="$seed" -p cmd_vel_stamped:=true \
  -p wait_for_subscribers:=2 -p "wait_for_topics:=$recorded" -p exit_when_done:=true \
  -p metrics_file:="$out/metrics.json"

# The episode ends when the simulator exits; a node that dies early ends it too.
deadline=$(( SECONDS + ${LN_EPISODE_TIMEOUT:-600} ))
sim_pid="$(ln_pid_of simulator)"
while kill -0 "$sim_pid" 2>/dev/null; do
  ln_check_running planner recorder
  if [ "$SECONDS" -ge "$deadline" ]; then
    ln_log "the episode did not end within ${LN_EPISODE_TIMEOUT:-600} s"
    exit 1
  fi
  sleep 0.2
done
sim_status=0
wait "$sim_pid" || sim_status=$?
ln_stop_all
if [ "$sim_status" != 0 ] || [ ! -s "$out/metrics.json" ]; then
  ln_log "the simulator failed (exit $sim_status); see $out/logs/simulator.log"
  tail -n 20 "$out/logs/simulator.log" >&2
  exit 1
fi
if [ ! -f "$bag/metadata.yaml" ]; then
  ln_log "the bag $bag was not closed; see $out/logs/recorder.log"
  exit 1
fi

"$ln_py" -m legible_nav bag-metrics "$bag" --plot "$out/run.png" >&2 || \
  ln_log "bag-metrics failed on $bag"
echo "bag: $bag"
echo "plot: $out/run.png"
echo "logs: $out/logs"
tail -n 1 "$out/metrics.json"
