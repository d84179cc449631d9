# Parameters for launch_configs/mount_sim.launch.py (ROS 2 parameter-file layout).
mount_sim:
  ros__parameters:
    domain_id: 0          # ROS_DOMAIN_ID of the DDS domain
    namespace: ""         # prefix for the node's topics, e.g. "/rig1"
    engine: rapier        # rapier | linear
    substeps: 8           # rapier steps per 250 µs tick, or "auto"
    rt_priority: 0        # SCHED_FIFO priority of the tick thread; 0 = normal scheduling
