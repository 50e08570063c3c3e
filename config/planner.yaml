# Parameters of the legible_nav planner node:
#   ros2 run legible_nav planner --ros-args --params-file config/planner.yaml
# (or lib/legible_nav/planner, or python -m legible_nav.nodes.planner, with the same args).
# Every parameter has a description and its allowed range in the node
# (ros2 param describe /planner <name>), both from legible_nav/core/params.py and
# legible_nav/nodes/ros_params.py; a value outside it stops the node at start-up with a
# message naming the parameter. Doubles need a decimal point (1.0, not 1). The values set
# here are the node's own defaults: a node started without this file runs the same.
# '/**' applies the file to a node of any name in any namespace (-r __ns:=/robot1,
# -r __node:=planner_left); write the node's full name instead to aim at one node only.
/**:
  ros__parameters:
    # Robot method preset: ours (legible & proactive IBR), oc, vibr, sfm, hj.
    method: ours
    rate_hz: 10.0               # planning rate (Hz)
    lockstep: false             # true: plan once per state set, for the lockstep simulator
    # cmd_vel as TwistStamped, as Nav2 stacks take it (enable_stamped_cmd_vel) and as the
    # lockstep simulator needs it; false: a plain Twist, as teleop tools publish.
    cmd_vel_stamped: true
    frame_id: odom              # world frame; poses/goals in other frames are rejected
    robot_frame: base_link      # frame_id of the stamped cmd_vel
    humans: [human]             # ids: topics <id>/pose, <id>/twist, <id>/goal_pose
    # peripheral: []            # ids predicted at constant velocity (<id>/pose, <id>/twist)
    # People appearing at run time: <people_namespace>/<id>/pose (PoseStamped), <id>/twist
    # (TwistStamped) and <id>/goal_pose, found in the ROS graph once a second; '' = none.
    # In real time the robot starts moving only once this discovery has settled (1-5 s
    # after odometry arrives), so it does not drive blind into people not yet subscribed.
    people_namespace: people
    max_modelled_humans: 4      # people modelled in IBR: those nearest the robot's plan
    max_peripheral_humans: 20   # more people predicted at constant velocity; the rest: none
    goal_tolerance: 0.2         # m: stop at the goal; 0 = never stop
    odom_timeout: 0.5           # s: older odometry -> zero velocity
    human_timeout: 1.0          # s: older track -> constant-velocity peripheral agent
    human_drop_timeout: 3.0     # s: older track (peripheral too) -> held as an obstacle
    hold_time: 10.0             # s: held this long where last seen, then forgotten, and
                                # the robot proceeds carefully this long again
    hold_growth: 0.2            # m/s: a held obstacle's radius grows by this
    careful_speed: 0.5          # m/s: highest speed while proceeding carefully
    # The robot's limits (limits.*), the safety settings (safety.*) and careful_speed are the
    # operator's: fixed at start-up unless this is true (a change over the parameter
    # services is then refused, saying why). See docs/reliability.md for SROS2.
    allow_runtime_limit_changes: false
    walls_file: ''              # scenario YAML whose walls and obstacles the planner avoids
    # What is in the way besides people (no TF: frames are checked, not transformed).
    # scan (sensor_msgs/LaserScan): in robot_frame, or in scan_frame at scan_pose on the robot.
    scan_frame: ''              # the laser's frame; '' = scans in robot_frame only
    scan_pose: [0.0, 0.0, 0.0]  # [x (m), y (m), yaw (rad)] of scan_frame in robot_frame
    scan_timeout: 0.5           # s: a scan that arrived longer ago is not used
    human_filter_radius: 0.6    # m: scan and costmap points this near a tracked person are
                                # the person (left to its model); 0 = none
    # costmap (nav_msgs/OccupancyGrid in frame_id, e.g. Nav2's local costmap in odom):
    occupied_threshold: 100     # cells >= this are obstacles (100: Nav2 lethal, map occupied);
                                # unknown (-1) is free
    # plan (nav_msgs/Path in frame_id, as Nav2's planner server publishes): a route to follow.
    route_lookahead: 3.0        # m: each step's goal is this far ahead on the route
    # A real-time deadline per planning step (ms), so that a robot gets a command in time
    # (the paper's presets, as the `episode` and `experiment` commands run them, have none).
    # Lockstep runs set 0.0 = none, since a deadline makes the result depend on the CPU.
    max_planning_ms: 80.0
    # Overrides of the method preset (legible_nav/core/params.py). Unset, each takes the value
    # of the preset chosen by `method`; the values below are those of `ours` (the defaults).
    # Uncomment to override (for any method).
    # dt: 0.1                       # planner time step (s)
    # horizon: 25                   # planning horizon N (steps)
    # ibr_rounds: 3                 # IBR rounds K
    # ibr_tolerance: 0.02           # end IBR once a round moves no plan more (m); 0 = always
    #                               # K rounds, as the paper's presets (here the node's own)
    # respond: true                 # modelled humans respond to the robot (false = OC)
    # warm_ideals: true             # people's ideals from their last, ending once settled
    #                               # (false: the paper's schedule; here the node's own)
    # wall_slack_weight: 10000.0    # weight of the wall-constraint slack
    # ego:                          # the robot's own problem
    #   control_weights: [1.0, 1.0]     # R = diag(w_omega, w_a)
    #   markup: 1.05                    # mu: running control cost weighted mu^(t+1)
    #   goal_weights: [10.0, 10.0]      # Q_N on the final position
    #   trust_weight: 5.0               # beta, proximal cost
    #   slack_weight: 150.0             # gamma_0 on collision slack squared
    #   slack_discount: 0.98            # gamma
    #   budget: 0.2                     # inconvenience budget rho; negative = off
    #   collision_radius: 1.0           # r = sum of both agents' radii (m)
    #   inconvenience_weights: [1.0, 1.0, 0.1]
    #   ideal_iterations: 3             # SCP iterations of the ideal problem
    #   follower_iterations: 1          # SCP iterations per follower solve
    # other:                        # the cost the robot assumes for each human (same keys)
    #   markup: 1.05
    #   budget: 0.2
    # limits:                       # common to every agent
    #   omega_max: 1.0                  # rad/s
    #   accel_max: 1.5                  # m/s^2
    #   v_min: 0.0                      # m/s
    #   v_max: 1.5                      # m/s, > v_min
    # solver:                       # OSQP
    #   eps_abs: 5.0e-06
    #   eps_rel: 5.0e-06
    #   max_iter: 4000
    #   check_termination: 5
    #   polishing: false
    #   budget_iterations: 6            # most budget corrections per solve
    #   early_tolerance: 0.001          # among obstacles: SCP iterations, IBR rounds but the last
    safety:                         # the safety behaviour beyond the paper
      # On: the robot-facing default, what the node runs with or without this file. The
      # paper's presets, as the `episode` and `experiment` commands run them, have it off.
      enabled: true
      # trigger_radius: 0.95            # m: a plan this close to a prediction is re-solved
      # radius: 1.05                    # m: collision radius of the re-solve
      # check_time: 1.0                 # s: how far ahead the predictions are trusted
      # slack_weight: 1000.0            # gamma_0 of the re-solve
      # iterations: 2                   # SCP iterations of the re-solve
      # slack_penalty: 10000.0          # exact penalty per metre of collision slack
      # stop_radius: 0.8                # m: the command guard keeps this from everyone; <= radius
      # look_ahead: 3.5                 # s: the guard takes people walking on this long
      # command_hold: 0.3               # s: the guard takes a command to last this long
      # may_stop_within: 2.5            # m: people walking away this close may stop there
      # may_turn_within: 1.5            # m: and this close may turn back (the guard; not
      #                                 #   those who just passed the robot head-on)
