# Parameters of the reference driver (ehas_plant.reference_driver): the driver contract of
# docs/driver.md around an emulated valve-cylinder, with injectable feedback faults. Load with
#   --ros-args --params-file ehas_ws/src/ehas_plant/config/reference_driver.yaml
# SI units.
/**:
  ros__parameters:
    # emulated cylinder (read-only): steady speed per valve volt [m/s/V], velocity lag [s],
    # usable stroke [m], position at start-up [m]
    velocity_gain: 0.005
    time_constant: 0.02
    stroke: 0.3
    initial_position: 0.05
    # actuator/state samples per second [Hz]
    publish_rate: 1000.0
    # valve closed (0 V) when no command arrived for this long [s]
    command_timeout: 0.1
    # injected feedback fault: none, silence, nan, out_of_range, stale_stamps, duplicate_stamps,
    # jitter (ehas_plant.driver_support.FAULTS)
    fault: none
    # relative interval jitter of the 'jitter' fault, 0..1
    jitter: 0.5
    # SCHED_FIFO priority 1..99 of the process where permitted (0: normal scheduling) and
    # mlockall, read-only; without the permission the node logs one warning saying how to grant
    # it and runs normally; the log and /diagnostics name the policy it got
    realtime_priority: 50
    lock_memory: false
