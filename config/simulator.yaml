# Parameters of the legible_nav simulator node:
#   ros2 run legible_nav simulator --ros-args --params-file config/simulator.yaml
# The values set here are the node's own defaults: a node started without this file runs the
# same. '/**' applies the file to a node of any name in any namespace (-r __ns:=/robot1,
# -r __node:=sim2); write the node's full name instead to aim at one node only.
/**:
  ros__parameters:
    # lockstep: publish a state, wait for the planner's TwistStamped with its stamp, step
    # (exactly reproducible; the planner needs lockstep: true). realtime: step every dt on
    # the wall clock with the latest cmd_vel (human in the loop).
    mode: lockstep
    # 'head-on:K' (K in 0..198, the paper's head-on set) or a scenario YAML file; the
    # optional robot_start, robot_goal, human_starts, human_goals override its agents.
    scenario: head-on:0
    # teleop (<id>/cmd_vel, last command held) or a simulated human: ibr, oc,
    # less_cooperative, unaware, constant_velocity; comma-separated for one per human.
    human_mode: ibr
    seed: 0                     # seed of the human control noise
    noise: 0.05                 # u (1 + noise xi), xi ~ N(0, I)
    dt: 0.1                     # s
    duration: -1.0              # s; 0 = never end; negative = the scenario's (5 s head-on)
    goal_tolerance: -1.0        # m: end when all are this close; negative = scenario's
    cmd_vel_stamped: true       # cmd_vel is TwistStamped: lockstep needs it
    frame_id: odom
    robot_frame: base_link
    cmd_timeout: 0.5            # realtime: brake when cmd_vel is older (s)
    lockstep_timeout: 1.0       # lockstep: re-send the state when no answer came (s)
    wait_for_subscribers: 1     # lockstep: start when odom has this many subscribers
    # wait_for_topics: [cmd_vel, local_plan]   # lockstep: and when each has another subscriber
    # lockstep: then wait this long (s) for every endpoint, a recorder's too, to match
    start_delay: 1.0
    exit_when_done: false
    metrics_file: ''            # write the episode's metrics JSON here ('' = no)
    method: ''                  # label for the metrics; '' = the planner's (/diagnostics)
    diagnostics_timeout: 2.0    # s to wait at the end for the planner's /diagnostics
    # The scenario's static obstacles and route. scan: sensor_msgs/LaserScan from the robot
    # (frame robot_frame, sensor-data QoS), obstacles and people (discs of body_radius) seen,
    # cast from each state as it is published, at most one per state, published before it.
    publish_scan: true
    scan_rate: 10.0             # Hz of simulated time; >= 1 / dt: every state has its scan
    scan_beams: 360             # a full turn from -pi
    scan_range: 10.0            # m; +inf for no return
    body_radius: 0.5            # m: a person's disc in the scan (collision_radius / 2)
    # costmap: nav_msgs/OccupancyGrid (latched, frame_id) of the obstacles, 100 / 0 per cell
    publish_costmap: true
    costmap_resolution: 0.05    # m per cell
    costmap_margin: 1.0         # m of free cells around the obstacles
    publish_plan: true          # plan: the scenario's route as nav_msgs/Path (latched)
