# Parameters for launch_configs/mount_sim.launch.py (ROS 2 parameter-file layout).
mount_sim:
  ros__parameters:
    domain_id: 0          # ROS_DOMAIN_ID of the DDS domain
    namespace: ""         # prefix for the node's topics, e.g. "/rig1"
    engine: rapier        # rapier | linear
    substeps: 8           # rapier substeps per 250 µs tick, or "auto"
    rt_priority: 0        # SCHED_FIFO priority of the tick thread; 0 = normal scheduling
    excitation_topics: ["/excitation/torque"]   # WrenchStamped inputs at the drive unit, summed
    stale_timeout: 0.5    # s: an input not refreshed for this long is released to zero
    input_limit: 1.0e5    # N, N·m: inputs with a larger component are rejected
    schedule_horizon: 1.0 # s: inputs stamped up to this far ahead apply at their stamp's tick
    per_mount_topics: false   # true: /mount/<name>/force per mount instead of /mount/force
    sim_time: false       # true: stamps from 0 in simulation time, published on /clock
    real_time_factor: 1.0 # with sim_time: simulated seconds per wall-clock second
